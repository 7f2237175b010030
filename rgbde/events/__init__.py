"""Events: the one container (a structured array x, y, t [us], p), the ESIM-style
simulator, DAVIS noise and the Event Spike Tensor. (``display`` is left out: it
imports matplotlib.)"""

from rgbde.events.array import EVENT_DTYPE, make_events, validate_events
from rgbde.events.noise import NoiseParams, add_white_noise, fit_noise
from rgbde.events.simulator import EventSimulator, simulate, simulate_adaptive, simulate_to_tensor
from rgbde.events.spike_tensor import crop_tensor, cropped_spike_tensor, random_crop_offset, spike_tensor

__all__ = [
    "EVENT_DTYPE",
    "EventSimulator",
    "NoiseParams",
    "add_white_noise",
    "crop_tensor",
    "cropped_spike_tensor",
    "fit_noise",
    "make_events",
    "random_crop_offset",
    "simulate",
    "simulate_adaptive",
    "simulate_to_tensor",
    "spike_tensor",
    "validate_events",
]
