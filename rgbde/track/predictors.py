"""The networks behind the trackers' predictor interfaces (``rgbde.track.learned``).

Each predictor owns its preprocessing, the same code path as its training data:

* event: the spike tensor of the window (9 bins over 33 ms, positive minus
  negative counts on the full sensor), cropped to the projected box around the
  previous pose in the event camera and resized to the net's input (raw
  counts: the net divides by the training set's ``tensor_max`` itself);
* frame: ``rgbde.learn.frame_samples.frame_input_from_observation`` (r(P)
  rendered into the crop of the previous pose, the RGB-D frame cropped there).

Outputs are denormalised with the label ranges stored in the weights.
"""

from __future__ import annotations

import numpy as np

from rgbde.geometry import CameraModel, box_crop


def _torch_threads() -> None:
    import torch

    # Trackers run one sample at a time: intra-op threads beyond the cores only fight.
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))


class EventNetPredictor:
    """The event net as an ``EventDeltaPredictor`` (delta in the event camera frame)."""

    def __init__(self, model, meta: dict, event_camera: CameraModel, *, object_width_m: float | None = None):
        self.model = model
        self.meta = meta
        self.camera = event_camera
        data = meta.get("data_config", {})
        self.size = int(meta["input_size"])
        self.bins = int(data.get("bins", 9))
        self.window_us = int(data.get("window_us", 33_333))
        box = data.get("box_width_m") or meta.get("object", {}).get("crop_width_m")
        self.width_m = float(box if box is not None else (object_width_m or 0.18))
        self.trans_range = float(meta["trans_range_m"])
        self.rot_range = float(meta["rot_range_rad"])
        _torch_threads()

    def network_input(self, events, t0_us: int, t1_us: int, T_event_obj: np.ndarray) -> np.ndarray:
        """(bins, S, S) float32 raw counts for the window ``[t1_us - window, t1_us)``."""
        from rgbde.events import crop_tensor, spike_tensor

        t_start = int(t1_us) - self.window_us
        ev = events[(events["t"] >= t_start) & (events["t"] < t1_us)] if len(events) else events
        full = spike_tensor(ev, self.camera.width, self.camera.height, t0_us=t_start, window_us=self.window_us,
                            bins=self.bins)
        window = box_crop(self.camera, T_event_obj, self.width_m)
        return crop_tensor(full, window, self.size)

    def predict(self, events, t0_us, t1_us, T_event_obj):
        import torch

        if T_event_obj[2, 3] <= 0:
            return np.zeros(3), np.zeros(3)
        x = torch.from_numpy(np.ascontiguousarray(self.network_input(events, t0_us, t1_us, T_event_obj)))[None]
        with torch.inference_mode():
            y = self.model(x)[0].double().numpy()
        return y[:3] * self.trans_range, y[3:] * self.rot_range


class FrameNetPredictor:
    """The RGB-D net as a ``FrameDeltaPredictor`` (delta in the RGB camera frame)."""

    def __init__(self, model, meta: dict, rgb_camera: CameraModel, ctx=None):
        from rgbde.learn.context import default_context

        self.model = model
        self.meta = meta
        self.camera = rgb_camera
        self.size = int(meta["input_size"])
        self.ctx = ctx or default_context()
        self.trans_range = float(meta["trans_range_m"])
        self.rot_range = float(meta["rot_range_rad"])
        _torch_threads()

    def predict(self, rgb, depth, T_rgb_obj):
        import torch

        from rgbde.learn.frame_samples import frame_input_from_observation

        a, b = frame_input_from_observation(rgb, depth, self.camera, T_rgb_obj, self.ctx, self.size)
        ta = torch.from_numpy(np.asarray(a, dtype=np.float32))[None]
        tb = torch.from_numpy(np.asarray(b, dtype=np.float32))[None]
        with torch.inference_mode():
            y = self.model(ta, tb)[0].double().numpy()
        return y[:3] * self.trans_range, y[3:] * self.rot_range


def load_event_predictor(path, event_camera: CameraModel) -> EventNetPredictor:
    """The event net from ``path`` (default: the shipped weights)."""
    from rgbde.learn.weights import load_weights, shipped_path

    model, meta = load_weights(path or shipped_path("event"), kind="event")
    return EventNetPredictor(model, meta, event_camera)


def load_frame_predictor(path, rgb_camera: CameraModel) -> FrameNetPredictor:
    """The RGB-D net from ``path`` (default: the shipped weights)."""
    from rgbde.learn.weights import load_weights, shipped_path

    model, meta = load_weights(path or shipped_path("frame"), kind="frame")
    return FrameNetPredictor(model, meta, rgb_camera)
