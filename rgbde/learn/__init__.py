"""Learning: training samples, the event and RGB-D networks, datasets, training,
validation and shipped weights (paper sections 4.1-4.4, Garon et al. 2018).

Submodules are imported on use (torch is heavy); the registry
(``rgbde.learn.registry``) ties a *kind* (``event`` or ``frame``) to its sample
generator, data configuration, network and label ranges.
"""

__all__ = ["context", "registry"]
