"""engine/view"""
