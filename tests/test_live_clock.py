"""The online clock fit recovers a known offset and drift from jittered arrivals with outliers."""

import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.live.clock import ClockMapping, OnlineClockFit, RigClock, fit_clock


def synthetic_arrivals(seed, *, n=3000, period_us=33_333, offset_us=-1_234_567.0, drift_ppm=80.0,
                       jitter_us=400.0, outlier_frac=0.05):
    """Device times every frame; arrivals = mapped time + a latency of ``jitter_us`` (Gaussian) and, for
    ``outlier_frac`` of them, 5-60 ms more (a late USB transfer)."""
    rng = np.random.default_rng(seed)
    device = 10_000_000 + np.arange(n, dtype=np.int64) * period_us
    latency = np.abs(rng.normal(0.0, jitter_us, n))
    late = rng.random(n) < outlier_frac
    latency[late] += rng.uniform(5_000, 60_000, late.sum())
    true_host = device + offset_us + drift_ppm * 1e-6 * (device - device[0])
    return device, np.rint(true_host + latency).astype(np.int64), late


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fit_recovers_offset_and_drift(seed):
    device, host, late = synthetic_arrivals(seed)
    m = fit_clock(device, host)
    # The offset includes the median latency of the inliers (|N(0, 400)|: 270 us); drift to 1 ppm over 100 s.
    assert m.offset_us == pytest.approx(-1_234_567.0 + 270.0, abs=60.0)
    assert m.drift_ppm == pytest.approx(80.0, abs=1.0)
    assert m.num_inliers <= (~late).sum() + 10 and m.num_inliers > 0.85 * len(device)
    # Plain least squares is pulled by the late arrivals (about 1.6 ms here): the robust fit is not.
    plain = np.polyfit((device - device[0]).astype(float), (host - device).astype(float), 1)[1]
    assert plain - m.offset_us > 1000.0


def test_mapping_inverts():
    m = ClockMapping(offset_us=-5e6, drift=3e-5, ref_device_us=1_000_000, residual_sigma_us=1.0,
                     num_samples=10, num_inliers=10)
    d = np.array([1_000_000, 2_000_000, 100_000_000], dtype=np.int64)
    np.testing.assert_array_equal(m.host_us(d), d - 5_000_000 + np.rint(3e-5 * (d - 1_000_000)).astype(int))
    np.testing.assert_allclose(m.device_us(m.host_us(d)), d, atol=1)
    assert ClockMapping.from_dict(m.to_dict()) == m


def test_online_fit_thins_and_keeps_its_span():
    device, host, _ = synthetic_arrivals(3, n=5000, outlier_frac=0.0)
    fit = OnlineClockFit("kinect", max_samples=256)
    for d, h in zip(device, host):
        fit.add(d, h)
    assert fit.total == 5000 and 128 <= len(fit) <= 256
    d_kept, _ = fit.samples()
    assert d_kept[0] == device[0] and d_kept[-1] == device[-1]
    assert fit.mapping.drift_ppm == pytest.approx(80.0, abs=3.0)


def test_one_sample_gives_the_offset_and_none_gives_none():
    fit = OnlineClockFit("events")
    assert fit.mapping is None
    fit.add(100, 1100)
    assert fit.mapping.offset_us == 1000 and fit.mapping.drift == 0.0
    with pytest.raises(InputError, match="clock samples"):
        fit_clock([], [])


def test_rig_clock_offset_or_host_fits():
    kinect, events = OnlineClockFit("kinect"), OnlineClockFit("events")
    assert RigClock(kinect, events, offset_us=250).event_us(1000) == 1250
    rig = RigClock(kinect, events)
    with pytest.raises(InputError, match="no event packet"):
        rig.event_us(1000)
    # Kinect device 0 arrives at host 5_000_000; event time 1_700_000_000_000_000 arrives at host 5_000_000 too.
    for k in range(50):
        kinect.add(k * 33_333, 5_000_000 + k * 33_333)
        events.add(1_700_000_000_000_000 + k * 1000, 5_000_000 + k * 1000)
    assert rig.event_us(10 * 33_333) == 1_700_000_000_000_000 + 10 * 33_333
    assert rig.to_dict()["rule"] == "host clock fits"
