"""engine/structure"""
