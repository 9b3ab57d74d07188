"""Applications: compositions of the whole library (commands' work, done in Python).

This layer sits above :mod:`anyimagenav.eval`, :mod:`anyimagenav.sim` and
:mod:`anyimagenav.viz`; nothing below imports it. Each module holds one
command's work as a function the CLI calls:

- :mod:`anyimagenav.apps.navigate`: ``anyimagenav navigate``, the reference agent
  on your own scan and goal photo.
"""
