"""A learned tracker followed by a checked ICP correction: ``frame+icp`` and ``cascade+icp``.

After the wrapped tracker's step (the RGB-D net's iterations, after the event
net's delta for the cascade), one point-to-plane ICP correction
(``rgbde.track.icp.refine_pose_icp``) of the model points visible at that pose
against the measured depth around it is kept only when ``Acceptance`` says the
fit got better and the correction is small; otherwise the learned pose stands.
The learned tracker keeps its robustness to fast motion (ICP starts where the
networks put the object, not at the previous frame's pose), ICP adds the
precision of fitting the measured surface.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from rgbde.track.base import Observation
from rgbde.track.icp import Acceptance, IcpFitter, IcpSettings, IcpStats

#: The suffix that names a tracker followed by the ICP correction (``cascade+icp``).
ICP_SUFFIX = "+icp"


class IcpRefinedTracker:
    """``tracker`` followed by a checked ICP correction of its pose.

    Args:
        tracker: a learned tracker (``rgbde.track.learned``); its ``correct`` is
            how the kept correction becomes its pose for the next step (keeping
            its motion so far, unlike ``reset``).
        mesh, diameter_m, rgb_camera, renderer, settings: as for ``rgbde.track.icp.IcpFitter``.
        accept: when a correction is kept.

    ``reasons`` counts the outcomes (``IcpStats.reason``) since construction;
    ``last_stats`` is the last step's ``IcpStats``.
    """

    def __init__(self, tracker, mesh, diameter_m: float, rgb_camera, *, renderer=None,
                 settings: IcpSettings = IcpSettings(), accept: Acceptance = Acceptance()):
        self.tracker = tracker
        self.name = tracker.name + ICP_SUFFIX
        self.fit = IcpFitter(mesh, diameter_m, rgb_camera, renderer=renderer, settings=settings)
        self.accept = accept
        self.reasons: Counter = Counter()
        self.last_stats: IcpStats | None = None

    @property
    def lost(self) -> bool:
        return bool(self.tracker.lost)

    @property
    def before_step(self):
        """The wrapped tracker's per-frame hook (oracle predictors in tests), if any."""
        return getattr(self.tracker, "before_step", None)

    def reset(self, T_rgb_obj: np.ndarray) -> None:
        self.tracker.reset(T_rgb_obj)

    def step(self, observation: Observation) -> np.ndarray:
        T_learned = self.tracker.step(observation)
        if self.tracker.lost:
            self.last_stats = IcpStats("tracker lost")
        else:
            T, accepted, self.last_stats = self.fit(observation.depth, T_learned, self.accept)
            if accepted:
                self.tracker.correct(T)  # a refinement of this step: the tracker keeps its motion so far
                T_learned = T
        self.reasons[self.last_stats.reason] += 1
        return np.array(T_learned, dtype=np.float64)


__all__ = ["ICP_SUFFIX", "IcpRefinedTracker"]
