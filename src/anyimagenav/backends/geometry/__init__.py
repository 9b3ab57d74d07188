"""Multi-view geometry backends; one adapter per module, imported on use (see the registry).

``weightfree`` (:class:`~anyimagenav.backends.geometry.weightfree.WeightFreeGeometry`)
needs no weights; the neural adapters (``da3``, ``vggt``, ``pi3``) import torch
only when constructed.
"""
