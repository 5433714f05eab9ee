"""engine/formats"""
