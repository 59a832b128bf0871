"""Leaf helpers every layer uses: argument checks, atomic files and JSON, CSV tables, optional
extras, torch's thread count, the names the command line checks before anything heavy loads, and
the one progress bar of a command. They import nothing of the package but the task layer's checks.
"""
