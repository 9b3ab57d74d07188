"""Dense feature backends; one adapter per module, imported on use (see the registry).

``handcrafted`` (:class:`~anyimagenav.backends.features.handcrafted.HandcraftedFeatures`)
needs no weights; the neural adapters (``efficientnet``, ``dinov2``, ``clip``)
import torch only when constructed.
"""
