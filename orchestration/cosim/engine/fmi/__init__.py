"""engine/fmi"""
