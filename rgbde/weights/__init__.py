"""Shipped network weights for the default object (``event.safetensors``, ``frame.safetensors``).

Load them with ``rgbde.learn.weights.load_weights(rgbde.learn.weights.shipped_path(kind))``;
how they were made is in ``docs/training.md``.
"""
