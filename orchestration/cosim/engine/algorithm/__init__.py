"""engine/algorithm"""
