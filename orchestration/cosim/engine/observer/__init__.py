"""engine/observer"""
