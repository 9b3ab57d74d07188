"""Compositions of everything: each command's work, done in Python.

The top layer (docs/architecture.md): modules here may import the agent, the
simulator, evaluation and pictures; nothing below imports them. ``anyimagenav
eval`` runs :class:`~anyimagenav.apps.agent_runner.AgentEpisodeRunner` in each
worker by its dotted path; ``anyimagenav demo`` is :func:`~anyimagenav.apps.demo.run_demo`;
``anyimagenav navigate`` (the reference agent on your own scan and goal photo) is
:func:`~anyimagenav.apps.navigate.navigate`.
"""
