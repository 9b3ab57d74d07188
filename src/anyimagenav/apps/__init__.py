"""Compositions of everything: the demo and the reference agent's episode runner.

The top layer (docs/architecture.md): modules here may import the agent, the
simulator, evaluation and pictures; nothing below imports them. ``anyimagenav
eval`` runs :class:`~anyimagenav.apps.agent_runner.AgentEpisodeRunner` in each
worker by its dotted path; ``anyimagenav demo`` is :func:`~anyimagenav.apps.demo.run_demo`.
"""
