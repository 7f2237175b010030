"""Event Spike Tensor, its crop and resize, the crop-offset augmentation, and event pictures."""

import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.events.array import make_events
from rgbde.events.display import event_image, last_timestamp_image, last_timestamp_rgb
from rgbde.events.spike_tensor import crop_tensor, cropped_spike_tensor, random_crop_offset, spike_tensor
from rgbde.geometry import CameraModel, CropWindow, box_crop, crop_resize, make_pose

W, H = 346, 260


def random_events(rng, n, t0=0, window=33_333, width=W, height=H):
    return make_events(rng.integers(0, width, n), rng.integers(0, height, n),
                       np.sort(rng.integers(t0, t0 + window, n)), rng.choice([-1, 1], n))


def test_voxels_are_positive_minus_negative_counts():
    rng = np.random.default_rng(0)
    ev = random_events(rng, 50_000, t0=-5_000, window=45_000)  # some before and after the window
    t0, window, bins = 1_000, 33_333, 9
    est = spike_tensor(ev, W, H, t0_us=t0, window_us=window, bins=bins)
    assert est.shape == (bins, H, W) and est.dtype == np.float32
    inside = ev[(ev["t"] >= t0) & (ev["t"] < t0 + window)]
    net = np.zeros((H, W))
    np.add.at(net, (inside["y"], inside["x"]), inside["p"])
    np.testing.assert_array_equal(est.sum(axis=0), net)
    b = (inside["t"] - t0) * bins // window
    expected = np.zeros((bins, H, W))
    np.add.at(expected, (b, inside["y"], inside["x"]), inside["p"])
    np.testing.assert_array_equal(est, expected)


def test_window_edges_keep_every_event_of_the_half_open_window():
    t0, window, bins = 500, 33_333, 9
    times = [t0 - 1, t0, t0 + 3_703, t0 + 3_704, t0 + window - 1, t0 + window]
    ev = make_events([0, 1, 2, 3, 4, 5], [0] * 6, times, [1] * 6)
    est = spike_tensor(ev, 6, 1, t0_us=t0, window_us=window, bins=bins)
    # bin = floor(d * 9 / 33_333): d = 3_703 -> 0, 3_704 -> 1 (3_704 * 9 = 33_336 >= 33_333).
    assert est[:, 0, 0].sum() == 0 and est[:, 0, 5].sum() == 0
    assert est[0, 0, 1] == 1 and est[0, 0, 2] == 1 and est[1, 0, 3] == 1 and est[bins - 1, 0, 4] == 1
    assert est.sum() == 4


def test_normalise_and_accumulate():
    rng = np.random.default_rng(1)
    ev = random_events(rng, 1_000, width=20, height=10)
    raw = spike_tensor(ev, 20, 10, t0_us=0)
    np.testing.assert_allclose(spike_tensor(ev, 20, 10, t0_us=0, normalise_by=4.0), raw / 4)
    before = ev.copy()
    out = spike_tensor(ev, 20, 10, t0_us=0)
    assert spike_tensor(ev, 20, 10, t0_us=0, out=out) is out
    np.testing.assert_array_equal(out, 2 * raw)
    assert np.array_equal(ev, before)


def camera():
    return CameraModel(W, H, 255.0, 255.0, 171.3, 128.9)


def blob_events(u, v, sigma=2.0, peak=20):
    """Events forming a Gaussian blob of counts centred on pixel (u, v), all positive, t = 0."""
    xs, ys, ts = [], [], []
    for y in range(int(v) - 7, int(v) + 8):
        for x in range(int(u) - 7, int(u) + 8):
            k = int(round(peak * np.exp(-((x - u) ** 2 + (y - v) ** 2) / (2 * sigma**2))))
            xs += [x] * k
            ys += [y] * k
            ts += [0] * k
    return make_events(xs, ys, ts, [1] * len(xs))


def centroid(image):
    v, u = np.mgrid[: image.shape[0], : image.shape[1]]
    return (u * image).sum() / image.sum(), (v * image).sum() / image.sum()


@pytest.mark.parametrize("offset", [(0.0, 0.0), (13.4, -7.9)])
def test_crop_of_a_known_pattern_lands_where_the_geometry_says(offset):
    cam = camera()
    point = np.array([0.031, -0.022, 0.6])
    pose = make_pose(np.eye(3), point)
    window = box_crop(cam, pose, 0.207).shifted(*offset)
    u, v = cam.project(point)
    ev = blob_events(u, v)
    cropped = cropped_spike_tensor(ev, W, H, window, t0_us=0, bins=1)[0]
    expected = window.camera(cam, 150).project(point)  # where the crop's camera sees the point
    got = centroid(cropped)
    assert got[0] == pytest.approx(expected[0], abs=0.3) and got[1] == pytest.approx(expected[1], abs=0.3)
    if offset == (0.0, 0.0):
        assert got[0] == pytest.approx(74.5, abs=0.3)


@pytest.mark.parametrize("window", [
    CropWindow(100.3, 50.7, 90.2),    # inside, upsampled
    CropWindow(-40.0, 200.5, 120.0),  # over two edges
    CropWindow(10.0, 5.0, 240.0),     # downsampled
    CropWindow(500.0, 10.0, 50.0),    # outside the sensor
    CropWindow(12.25, 30.75, 7.5),    # tiny
])
def test_fused_crop_equals_full_then_crop(window):
    rng = np.random.default_rng(2)
    ev = random_events(rng, 200_000)
    full = crop_tensor(spike_tensor(ev, W, H, t0_us=0), window)
    fused = cropped_spike_tensor(ev, W, H, window, t0_us=0)
    assert fused.shape == (9, 150, 150)
    assert np.array_equal(fused, full)
    normalised = cropped_spike_tensor(ev, W, H, window, t0_us=0, normalise_by=3.0)
    np.testing.assert_array_equal(normalised, full / np.float32(3))


def test_crop_tensor_matches_geometry_crop_resize():
    rng = np.random.default_rng(3)
    from scipy import ndimage

    smooth = ndimage.gaussian_filter(rng.normal(size=(3, H, W)), (0, 3, 3)).astype(np.float32)
    window = CropWindow(80.6, 40.2, 130.7)
    ours = crop_tensor(smooth, window)
    cv = crop_resize(np.transpose(smooth, (1, 2, 0)), window, 150)
    # OpenCV rounds sample positions to 1/32 px; ours uses exact weights.
    np.testing.assert_allclose(ours, np.transpose(cv, (2, 0, 1)), atol=0.02 * np.abs(smooth).max())


def test_random_crop_offset_is_half_normal_in_a_uniform_direction():
    rng = np.random.default_rng(4)
    offsets = np.array([random_crop_offset(rng, 25.0) for _ in range(20_000)])
    magnitude = np.hypot(offsets[:, 0], offsets[:, 1])
    assert magnitude.mean() == pytest.approx(25.0 * np.sqrt(2 / np.pi), rel=0.03)
    assert np.sqrt((magnitude**2).mean()) == pytest.approx(25.0, rel=0.03)
    angle = np.arctan2(offsets[:, 1], offsets[:, 0])
    assert abs(np.cos(angle).mean()) < 0.02 and abs(np.sin(angle).mean()) < 0.02
    assert random_crop_offset(np.random.default_rng(9)) == random_crop_offset(np.random.default_rng(9))


def test_bad_inputs():
    ok = make_events([1, 2], [1, 2], [0, 10], [1, -1])
    with pytest.raises(InputError, match="width"):
        spike_tensor(make_events([W], [0], [0], [1]), W, H, t0_us=0)
    with pytest.raises(InputError, match="height"):
        spike_tensor(make_events([0], [H], [0], [1]), W, H, t0_us=0)
    with pytest.raises(InputError, match="not sorted"):
        spike_tensor(make_events([1, 2], [1, 2], [10, 0], [1, 1]), W, H, t0_us=0)
    with pytest.raises(InputError, match="window_us"):
        spike_tensor(ok, W, H, t0_us=0, window_us=0)
    with pytest.raises(InputError, match="bins"):
        spike_tensor(ok, W, H, t0_us=0, bins=0)
    with pytest.raises(InputError, match="out"):
        spike_tensor(ok, W, H, t0_us=0, out=np.zeros((9, H, W)))
    with pytest.raises(InputError, match="window"):
        cropped_spike_tensor(ok, W, H, CropWindow(0, 0, 0), t0_us=0)
    with pytest.raises(InputError, match="tensor"):
        crop_tensor(np.zeros((H, W)), CropWindow(0, 0, 10))


# ------------------------------------------------------------------------ display


def test_event_image_colours_and_last_timestamps():
    ev = make_events([0, 1, 1, 2, 2], [0, 0, 0, 1, 1], [0, 5, 9, 10, 19], [1, -1, -1, 1, 1])
    image = event_image(ev, 3, 2, saturation=2)
    assert image.shape == (2, 3, 3) and image.dtype == np.uint8
    assert image[0, 0].tolist() == [128, 128, 255]  # one positive event: half-way to blue
    assert image[0, 1].tolist() == [255, 0, 0]      # two negative: red
    assert image[1, 2].tolist() == [0, 0, 255]      # two positive: blue
    assert image[1, 0].tolist() == [255, 255, 255]  # none: white
    stamps = last_timestamp_image(ev, 3, 2, 0, 20)
    assert stamps.dtype == np.float32
    np.testing.assert_allclose(stamps, [[0.0, 0.45, 0.0], [0.0, 0.0, 0.95]])
    rgb = last_timestamp_rgb(ev, 3, 2, 0, 20)
    assert rgb.shape == (2, 3, 3) and rgb[1, 0].tolist() == [255, 255, 255] and rgb[0, 0].tolist() != [255, 255, 255]
    with pytest.raises(InputError, match="width"):
        event_image(ev, 2, 2)
