"""Temporal sync: the paper's offset, pairing, and the offset found from the data."""

from fractions import Fraction

import numpy as np
import pytest

from rgbde.calib.sync import (
    estimate_offset,
    frame_difference_energy,
    pair_frames,
    paper_offset,
    synchronise,
    window_event_counts,
)
from rgbde.calib.synthetic import make_sync_sequence
from rgbde.errors import InputError


def test_paper_offset_is_exact():
    assert paper_offset(233_400, 30) == 7
    assert paper_offset(233_333, 30) == 6  # 6.99999 frames
    assert paper_offset(233_334, 30) == 7
    assert paper_offset(100_000, 30) == 3  # exactly 3.0: no float rounding down to 2
    assert paper_offset(1_000_000, 29.97) == 29
    assert paper_offset(1_001_001, Fraction(30000, 1001)) == 30
    with pytest.raises(InputError):
        paper_offset(-1, 30)


def test_pairs():
    p = pair_frames(5, 8, 3)
    np.testing.assert_array_equal(p, [[0, 3], [1, 4], [2, 5], [3, 6], [4, 7]])
    assert len(pair_frames(5, 6, 3)) == 3


@pytest.mark.parametrize("delta,seed", [(7, 0), (3, 1), (12, 2)])
def test_offset_recovered_exactly(delta, seed):
    seq = make_sync_sequence(n_frames=90, fps=30.0, delta=delta, seed=seed)
    res = synchronise(seq.frame_t_us, seq.fps, frames=seq.frames, events_t_us=seq.events["t"],
                      window_start_us=seq.window_start_us)
    assert res.paper_delta == delta
    assert res.estimate.delta == delta
    assert res.agree
    assert res.estimate.correlation > 0.8 and res.estimate.margin > 0.2
    assert tuple(res.pairs[0]) == (0, delta)


def test_signals():
    frames = np.zeros((3, 4, 4), np.uint8)
    frames[1, 0, 0] = 16
    np.testing.assert_allclose(frame_difference_energy(frames), [1.0, 1.0])
    counts = window_event_counts(np.array([0, 5, 10, 10, 25]), np.array([0, 10, 20]))
    np.testing.assert_array_equal(counts, [2, 2, 1])
    with pytest.raises(InputError, match="no offset"):
        estimate_offset(np.ones(20), np.ones(30))
