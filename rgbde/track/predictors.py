"""The networks behind the trackers' predictor interfaces (``rgbde.track.learned``).

Each predictor owns its preprocessing, the same code path as its training data:

* event: the spike tensor of the window (9 bins over 33 ms, positive minus
  negative counts on the full sensor), cropped to the projected box around the
  previous pose in the event camera and resized to the net's input (raw
  counts: the net divides by the training set's ``tensor_max`` itself);
* frame: ``rgbde.learn.frame_samples.frame_input_from_observation`` (r(P)
  rendered into the crop of the previous pose, the RGB-D frame cropped there).

Outputs are denormalised with the label ranges stored in the weights. The
networks run on a backend of ``rgbde.track.backends`` (ONNX Runtime by
default, eager PyTorch as the reference).
"""

from __future__ import annotations

import numpy as np

from rgbde.geometry import CameraModel, box_crop, view_rotation
from rgbde.track.backends import DEFAULT_BACKEND, TorchNet, load_net


def _to_camera_axes(y: np.ndarray, trans_range: float, rot_range: float, t_cam_obj, view_frame: bool):
    """Network output (6,) -> ``(t_d, rotvec_d)`` in camera axes (from the view frame if ``view_frame``)."""
    t_d, r_d = y[:3] * trans_range, y[3:] * rot_range
    if view_frame:
        R = view_rotation(t_cam_obj)
        t_d, r_d = R @ t_d, R @ r_d
    return t_d, r_d


def _as_net(net):
    """A backend callable; a bare torch module is wrapped in ``TorchNet`` (the reference path)."""
    try:
        import torch

        if isinstance(net, torch.nn.Module):
            return TorchNet(net)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass
    return net


class EventNetPredictor:
    """The event net as an ``EventDeltaPredictor`` (delta in the event camera frame).

    ``net``: a backend of ``rgbde.track.backends`` (or a torch module).
    """

    def __init__(self, net, meta: dict, event_camera: CameraModel, *, object_width_m: float | None = None,
                 view_frame: bool = True):
        self.net = _as_net(net)
        self.view_frame = view_frame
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

    def network_input(self, events, t0_us: int, t1_us: int, T_event_obj: np.ndarray) -> np.ndarray:
        """(bins, S, S) float32 raw counts for the window ``[t1_us - window, t1_us)``."""
        from rgbde.events import cropped_spike_tensor

        t_start = int(t1_us) - self.window_us
        ev = events[(events["t"] >= t_start) & (events["t"] < t1_us)] if len(events) else events
        window = box_crop(self.camera, T_event_obj, self.width_m)
        return cropped_spike_tensor(ev, self.camera.width, self.camera.height, window, t0_us=t_start,
                                    window_us=self.window_us, bins=self.bins, out_size=self.size)

    def predict(self, events, t0_us, t1_us, T_event_obj):
        if T_event_obj[2, 3] <= 0:
            return np.zeros(3), np.zeros(3)
        y = self.net(self.network_input(events, t0_us, t1_us, T_event_obj)[None])
        return _to_camera_axes(y, self.trans_range, self.rot_range, T_event_obj[:3, 3], self.view_frame)


class FrameNetPredictor:
    """The RGB-D net as a ``FrameDeltaPredictor`` (delta in the RGB camera frame).

    ``net``: a backend of ``rgbde.track.backends`` (or a torch module).
    """

    def __init__(self, net, meta: dict, rgb_camera: CameraModel, ctx=None, *, view_frame: bool = True):
        from rgbde.learn.context import default_context

        self.net = _as_net(net)
        self.view_frame = view_frame
        self.meta = meta
        self.camera = rgb_camera
        self.size = int(meta["input_size"])
        self.ctx = ctx or default_context()
        self.trans_range = float(meta["trans_range_m"])
        self.rot_range = float(meta["rot_range_rad"])

    def predict(self, rgb, depth, T_rgb_obj):
        from rgbde.learn.frame_samples import frame_input_from_observation

        a, b = frame_input_from_observation(rgb, depth, self.camera, T_rgb_obj, self.ctx, self.size)
        y = self.net(np.asarray(a, dtype=np.float32)[None], np.asarray(b, dtype=np.float32)[None])
        return _to_camera_axes(y, self.trans_range, self.rot_range, T_rgb_obj[:3, 3], self.view_frame)


def load_event_predictor(path, event_camera: CameraModel, *, backend: str = DEFAULT_BACKEND,
                         threads: int | None = None, object_ref: str | None = None,
                         test_time: str | None = None) -> EventNetPredictor:
    """The event net from ``path`` (default: the shipped weights) on ``backend``.

    ``object_ref``: the tracked object (``rgbde.assets.load_object``; default:
    the duck); weights trained for another object are an ``InputError``.
    ``test_time``: view averaging to run instead of the file's (``load_net``).
    """
    from rgbde.assets import load_object
    from rgbde.learn.weights import check_object, shipped_path

    path = path or shipped_path("event")
    net, meta = load_net(path, "event", backend=backend, threads=threads, test_time=test_time)
    check_object(meta, load_object(object_ref), path)
    return EventNetPredictor(net, meta, event_camera)


def load_frame_predictor(path, rgb_camera: CameraModel, *, backend: str = DEFAULT_BACKEND,
                         threads: int | None = None, object_ref: str | None = None) -> FrameNetPredictor:
    """The RGB-D net from ``path`` (default: the shipped weights) on ``backend``.

    ``object_ref``: the tracked object, rendered as the net's image A
    (``rgbde.assets.load_object``; default: the duck); weights trained for
    another object are an ``InputError``.
    """
    from rgbde.learn.context import context_for
    from rgbde.learn.weights import check_object, shipped_path

    path = path or shipped_path("frame")
    net, meta = load_net(path, "frame", backend=backend, threads=threads)
    ctx = context_for(object_ref)
    check_object(meta, ctx.object_model, path)
    return FrameNetPredictor(net, meta, rgb_camera, ctx)
