"""What the tutorial notebooks and a course use: the notebooks' helpers (`tutorial`), the
exercises' checkers (`checkers`, `task_checker`) and the room's interactive demo (`demo`).
"""
