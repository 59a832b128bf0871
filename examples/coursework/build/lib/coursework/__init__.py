"""A course's own code for dropdagger: a rule (`rules.CloseEnough`), a task and its expert
(`hover`). Installed, its entry points make them known by name: ``--rule close_enough``,
``--task hover/stay``; without installing, name them as ``coursework.rules:CloseEnough``,
``coursework.hover:stay`` and ``--expert coursework.hover:expert``."""
