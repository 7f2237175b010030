"""Network predictors: preprocessing equals the training path; weights of the wrong kind are refused."""

import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.events import cropped_spike_tensor, make_events
from rgbde.geometry import box_crop, compose, make_pose
from rgbde.learn import registry
from rgbde.learn.weights import save_weights, training_metadata
from rgbde.rig import default_rig
from rgbde.track.predictors import load_event_predictor, load_frame_predictor

RIG = default_rig()


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    d = tmp_path_factory.mktemp("w")
    out = {}
    for kind, size in (("event", 64), ("frame", 64)):
        cfg = registry.data_config(kind, "cpu", input_size=size)
        net = registry.make_network(kind, size)
        out[kind] = save_weights(d / f"{kind}.safetensors", net, training_metadata(kind, cfg, net))
    return out


def test_event_input_is_the_cropped_spike_tensor_of_the_33ms_before_the_frame(weights):
    pred = load_event_predictor(weights["event"], RIG.event_camera)
    rng = np.random.default_rng(0)
    n = 5000
    t = np.sort(rng.integers(0, 100_000, n))
    ev = make_events(rng.integers(0, 346, n), rng.integers(0, 260, n), t, rng.choice([-1, 1], n))
    T_ev = compose(RIG.T_event_rgb, make_pose(np.eye(3), [0.01, 0.0, 0.6]))
    x = pred.network_input(ev, 0, 90_000, T_ev)
    win = box_crop(RIG.event_camera, T_ev, pred.width_m)
    inside = ev[(ev["t"] >= 90_000 - 33_333) & (ev["t"] < 90_000)]
    ref = cropped_spike_tensor(inside, 346, 260, win, t0_us=90_000 - 33_333, window_us=33_333, bins=9,
                               out_size=pred.size)
    np.testing.assert_allclose(x, ref, atol=1e-5)
    t_d, r_d = pred.predict(ev, 0, 90_000, T_ev)
    assert np.all(np.abs(t_d) <= pred.trans_range + 1e-9) and np.all(np.abs(r_d) <= pred.rot_range + 1e-9)


def test_frame_predictor_runs_on_a_frame(weights):
    cam = RIG.rgb_camera.scaled(0.25)
    pred = load_frame_predictor(weights["frame"], cam)
    rgb = np.full((cam.height, cam.width, 3), 90, np.uint8)
    depth = np.full((cam.height, cam.width), 1.0, np.float32)
    t_d, r_d = pred.predict(rgb, depth, make_pose(np.eye(3), [0, 0, 0.6]))
    assert t_d.shape == (3,) and np.all(np.isfinite(r_d))


def test_weights_of_the_wrong_kind_are_refused(weights):
    with pytest.raises(InputError, match="frame net, not the event net"):
        load_event_predictor(weights["frame"], RIG.event_camera)
    with pytest.raises(InputError, match="does not exist"):
        load_frame_predictor(weights["frame"].with_name("missing.safetensors"), RIG.rgb_camera)


def test_deltas_come_from_the_view_frame_of_an_off_axis_object(weights):
    """The nets learn with the object on the optical axis: their delta is turned by ``view_rotation``."""
    from rgbde.geometry import view_rotation

    pred = load_event_predictor(weights["event"], RIG.event_camera)
    y = np.array([0.5, -0.25, 0.1, 0.2, 0.0, -0.4])
    pred.net = lambda *inputs: y  # a fixed network output
    T_ev = make_pose(np.eye(3), [0.15, -0.1, 0.6])
    R = view_rotation(T_ev[:3, 3])
    t_d, r_d = pred.predict(make_events([], [], [], []), 0, 33_333, T_ev)
    np.testing.assert_allclose(t_d, R @ (y[:3] * pred.trans_range), atol=1e-15)
    np.testing.assert_allclose(r_d, R @ (y[3:] * pred.rot_range), atol=1e-15)
    pred.view_frame = False
    t_raw, _ = pred.predict(make_events([], [], [], []), 0, 33_333, T_ev)
    np.testing.assert_allclose(t_raw, y[:3] * pred.trans_range)
    assert np.linalg.norm(t_raw - t_d) > 1e-3  # 15 deg off the axis: not a no-op


class RecordingNet:
    """A stand-in backend (``rgbde.track.backends``: batch in, first output row out): records its
    inputs and answers a fixed normalised delta."""

    def __init__(self, y):
        self.y = np.asarray(y, dtype=np.float32)
        self.inputs = []

    def __call__(self, *inputs):
        self.inputs.append([np.array(x) for x in inputs])
        return self.y.astype(np.float64)


def test_frame_predictor_feeds_the_net_what_training_feeds_it(weights):
    """The frame predictor's inputs are training's (A rendered at the prior, B cropped as in
    ``frame_input_from_observation``), and its output is training's label denormalised."""
    from rgbde.learn.context import default_context
    from rgbde.learn.frame_samples import (FrameDataConfig, denormalise_label, frame_input_from_observation,
                                           normalise_label, render_input, to_network_input)
    from rgbde.learn.weights import read_metadata
    from rgbde.track.predictors import FrameNetPredictor

    ctx = default_context()
    cam = ctx.rgb_camera
    meta = read_metadata(weights["frame"])
    cfg = registry.data_config("frame", "cpu", input_size=64)
    assert isinstance(cfg, FrameDataConfig)
    assert meta["trans_range_m"] == cfg.trans_range_m and meta["rot_range_rad"] == cfg.rot_range_rad
    T_prior = make_pose(np.eye(3), [0.0, 0.0, 0.6])  # on the optical axis: the view frame is the camera's
    T_true = make_pose(np.eye(3), [0.004, -0.002, 0.61])
    full = ctx.renderer.render(ctx.mesh, T_true, cam, light_dir=(0.0, 0.0, -1.0), ambient_ratio=0.5)
    label = normalise_label(np.array([0.004, -0.002, 0.01]), np.array([0.0, 0.05, 0.0]), cfg)
    net = RecordingNet(label)
    pred = FrameNetPredictor(net, meta, cam, ctx)
    t_d, r_d = pred.predict(full.rgb, full.depth, T_prior)
    (a, b), = net.inputs
    want_a, want_b = frame_input_from_observation(full.rgb, full.depth, cam, T_prior, ctx, 64)
    np.testing.assert_array_equal(a[0], want_a.astype(np.float32))
    np.testing.assert_array_equal(b[0], want_b.astype(np.float32))
    ren = render_input(ctx, cam, T_prior, 64)  # training's image A (make_frame_pair)
    np.testing.assert_array_equal(a[0], to_network_input(ren.rgb, ren.depth, T_prior[2, 3]).astype(np.float32))
    assert not np.array_equal(a[0], b[0])  # B shows the object where it is, not at the prior
    want_t, want_r = denormalise_label(label, cfg)
    np.testing.assert_allclose(t_d, want_t, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(r_d, want_r, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(t_d, [0.004, -0.002, 0.01], atol=1e-6)
