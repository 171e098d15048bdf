"""The interface: the command line and the figures.

May import every layer below it.
"""
