"""Observers: recording of variables, bond-energy and passivity books, CSV streams."""
