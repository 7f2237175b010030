"""Rig extrinsics: PnP on shared views (the paper's method), then a joint
bundle adjustment of all cameras and board poses with a robust loss.

Convention: ``T_cam_ref`` maps points from the reference camera's frame into
camera ``cam``'s frame (``docs/conventions.md``); for the RGB-D-E rig the
reference is the depth camera, so the results are ``T_rgb_depth`` and
``T_event_depth``, and ``T_event_rgb = T_event_depth @ inv(T_rgb_depth)``.
Translations in metres, residuals in pixels.

Views are matched across cameras by a key (the same board pose seen by several
cameras at once). A view whose board pose in one camera disagrees with the
others is reported and left out of that camera's data, never dropped silently.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rgbde.calib.intrinsics import MIN_VIEWS
from rgbde.calib.pnp import board_pose, residuals_px, rms_px
from rgbde.calib.targets import Chessboard, CircleGrid, Observation, Target
from rgbde.errors import InputError
from rgbde.geometry import (
    CameraModel,
    compose,
    deg_from_rad,
    invert,
    make_pose,
    matrix_from_rotvec,
    mm_from_m,
    rad_from_deg,
    rotation_angle,
    rotvec_from_matrix,
)

#: Two per-view estimates of one extrinsic agree when within these.
CONSENSUS_ROT_RAD = float(rad_from_deg(3.0))
CONSENSUS_T_M = 0.03
#: Residual [px] given to a point behind a camera or an invalid parameter step.
_REJECT_PX = 1e6



@dataclass(frozen=True)
class RigResult:
    """Extrinsics of every camera relative to ``reference``, with residuals.

    ``T_cam_ref[c]`` (4, 4): reference frame -> camera c (identity for the
    reference); ``T_cam_ref_pnp[c]``: the PnP-only estimate (average over shared
    views) that the bundle adjustment started from; ``cameras``: intrinsics after
    the adjustment (refined when ``refine_intrinsics``); ``T_ref_board[v]``: board
    pose of view v; ``residuals[c][v]`` (N, 2) [px].
    """

    reference: str
    cameras: dict
    T_cam_ref: dict
    T_cam_ref_pnp: dict
    T_ref_board: dict
    residuals: dict
    warnings: list = field(default_factory=list)
    excluded: list = field(default_factory=list)
    cost_history: dict = field(default_factory=dict)

    def T(self, a: str, b: str) -> np.ndarray:
        """``T_a_b`` (4, 4): points in camera b's frame -> camera a's frame."""
        return compose(self.T_cam_ref[a], invert(self.T_cam_ref[b]))

    def baseline_m(self, a: str, b: str) -> float:
        return float(np.linalg.norm(self.T(a, b)[:3, 3]))

    def rotation_deg(self, a: str, b: str) -> float:
        return float(deg_from_rad(rotation_angle(self.T(a, b)[:3, :3])))

    def rms_px(self, cam: str) -> float:
        return rms_px(list(self.residuals[cam].values()))

    def per_view_rms_px(self, cam: str) -> dict:
        return {v: rms_px(r) for v, r in self.residuals[cam].items()}

    def summary(self) -> dict:
        """Per camera: RMS, views, baseline and rotation relative to the reference."""
        out = {}
        for c in self.cameras:
            out[c] = {
                "rms_px": self.rms_px(c),
                "views": len(self.residuals[c]),
                "baseline_to_reference_m": self.baseline_m(c, self.reference),
                "rotation_to_reference_deg": self.rotation_deg(c, self.reference),
                "pnp_only_vs_refined_mm": float(mm_from_m(np.linalg.norm(self.T_cam_ref_pnp[c][:3, 3] - self.T_cam_ref[c][:3, 3]))),
                "pnp_only_vs_refined_deg": float(deg_from_rad(rotation_angle(self.T_cam_ref_pnp[c][:3, :3].T @ self.T_cam_ref[c][:3, :3]))),
            }
        return out


# ------------------------------------------------------------------- helpers


def average_pose(poses: list[np.ndarray]) -> np.ndarray:
    """Mean of rigid transforms: chordal L2 mean of the rotations, mean translation."""
    P = np.asarray(poses, dtype=np.float64)
    U, _, Vt = np.linalg.svd(P[:, :3, :3].sum(axis=0))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return make_pose(U @ D @ Vt, P[:, :3, 3].mean(axis=0))


def _pose_gap(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    """(rotation [rad], translation [m]) between two transforms."""
    return float(rotation_angle(A[:3, :3].T @ B[:3, :3])), float(np.linalg.norm(A[:3, 3] - B[:3, 3]))


def turn_is_a_symmetry(target: Target | None) -> bool:
    """Whether a detector may order the target's points from either end (read reversed: the board turned 180 deg).

    Every chessboard (the detector does not tell its ends apart), and a circle
    grid whose layout maps onto itself when turned (``CircleGrid.symmetric``:
    symmetric grids, asymmetric ones with an even number of rows).
    """
    return isinstance(target, Chessboard) or (isinstance(target, CircleGrid) and target.symmetric)


def _relabelings(obs: Observation, target: Target | None) -> list[tuple[str, Observation]]:
    """The observation as detected, and with its point order turned by 180 deg where the board's layout
    allows it (``turn_is_a_symmetry``: a detector may then order the points from either end)."""
    out = [("as detected", obs)]
    if turn_is_a_symmetry(target) and obs.n == target.n_corners:
        ids = target.rotated_ids()[obs.ids]
        out.append(("turned 180 deg", obs.with_ids(ids, target.object_points()[ids])))
    return out


def _consensus(estimates: list[tuple[str, str, np.ndarray]]) -> tuple[np.ndarray, dict]:
    """Pick the transform most per-view estimates agree with.

    ``estimates``: (view, labelling, T). Returns (mean of the agreeing ones, {view: labelling}).
    """
    best = None
    for _, _, E in estimates:
        support = {}
        for v, lab, T in estimates:
            r, t = _pose_gap(E, T)
            if r < CONSENSUS_ROT_RAD and t < CONSENSUS_T_M:
                err = r + t
                if v not in support or err < support[v][1]:
                    support[v] = (lab, err, T)
        score = (len(support), -sum(s[1] for s in support.values()))
        if best is None or score > best[0]:
            best = (score, support)
    support = best[1]
    return average_pose([s[2] for s in support.values()]), {v: s[0] for v, s in support.items()}


def _check_kept_views(c: str, k: str, shared: list, agreeing: dict, n_views: int, *, min_shared_views: int,
                      min_views: int) -> None:
    """Refuse to place camera ``c`` from too few consistent views (see ``calibrate_rig``)."""
    where = f"{c} images"
    if len(agreeing) < min_shared_views:
        raise InputError(where, f"only {len(agreeing)} of the {len(shared)} views shared with camera {k} give a "
                                f"board pose consistent with {k}'s (need {min_shared_views}): are these images of "
                                f"the same captures as {k}'s, paired by the right file numbers?")
    kept = n_views - (len(shared) - len(agreeing))
    if kept < min_views:
        raise InputError(where, f"keeps {kept} views after leaving out {len(shared) - len(agreeing)} of the "
                                f"{len(shared)} shared with camera {k} as inconsistent (need at least {min_views}): "
                                "are these images of the same captures, paired by the right file numbers?")


# ------------------------------------------------------------------- the rig


def calibrate_rig(observations: dict, cameras: dict, *, reference: str, target: Target | None = None,
                  refine_intrinsics: bool = True, loss: str = "soft_l1", f_scale_px: float = 1.0,
                  min_shared_views: int = 2, min_views: int = MIN_VIEWS) -> RigResult:
    """Extrinsics of all cameras from views of one board seen by several at once.

    ``observations[cam][view]``: the ``Observation`` of ``view`` (any hashable
    key shared between cameras) in camera ``cam``; ``cameras[cam]``: intrinsics
    (from ``calibrate_intrinsics``). Each camera is first placed by PnP on the
    views it shares with an already placed camera (the paper's method; for a
    symmetric board a view's corner order may be turned by 180 deg in one camera,
    which is detected and undone), then all extrinsics, board poses and (with
    ``refine_intrinsics``) intrinsics are refined together by
    ``scipy.optimize.least_squares`` with a robust ``loss`` (scale ``f_scale_px``).

    Raises:
        InputError: a camera shares fewer than ``min_shared_views`` views with
            the placed cameras whose board poses agree (counted after the
            inconsistent ones are left out: a wrong image folder or a wrong
            pairing), or keeps fewer than ``min_views`` views in all.
    """
    from scipy.optimize import least_squares

    names = list(cameras)
    if reference not in cameras:
        raise InputError("reference", f"reference camera {reference!r} is not one of {names}")
    for c in names:
        if c not in observations or not observations[c]:
            raise InputError(c, "camera has no usable view")
    warnings: list[str] = []
    excluded: list[str] = []

    # 1. board pose of every view in every camera, by PnP
    obs = {c: dict(observations[c]) for c in names}
    T_cb = {c: {v: board_pose(cameras[c], o) for v, o in obs[c].items()} for c in names}

    # 2. place cameras one by one from the reference, through shared views
    T_cam_ref = {reference: np.eye(4)}
    T_pnp = {reference: np.eye(4)}
    todo = [c for c in names if c != reference]
    while todo:
        best = None
        for c in todo:
            for k in T_cam_ref:
                shared = sorted(set(obs[c]) & set(obs[k]), key=str)
                if len(shared) >= min_shared_views and (best is None or len(shared) > len(best[2])):
                    best = (c, k, shared)
        if best is None:
            raise InputError(todo[0], f"shares fewer than {min_shared_views} views with the cameras placed so far "
                                      f"({sorted(T_cam_ref)}); capture views where the board is seen by both")
        c, k, shared = best
        estimates = []
        for v in shared:
            for lab, o in _relabelings(obs[c][v], target):
                T_c_board = T_cb[c][v] if lab == "as detected" else board_pose(cameras[c], o)
                estimates.append((v, lab, compose(T_c_board, compose(invert(T_cb[k][v]), T_cam_ref[k]))))
        T_c_ref, labels = _consensus(estimates)
        _check_kept_views(c, k, shared, labels, len(obs[c]), min_shared_views=min_shared_views, min_views=min_views)
        for v in shared:
            if v not in labels:
                excluded.append(f"{c}/{v}")
                warnings.append(f"{c}: view {v} gives a board pose inconsistent with camera {k}'s; left out of {c}'s data")
                del obs[c][v]
                del T_cb[c][v]
            elif labels[v] != "as detected":
                warnings.append(f"{c}: view {v} had its corners ordered from the other end of the board (turned by 180 deg); undone")
                o = dict(_relabelings(obs[c][v], target))[labels[v]]
                obs[c][v] = o
                T_cb[c][v] = board_pose(cameras[c], o)
        T_cam_ref[c] = T_c_ref
        T_pnp[c] = T_c_ref
        todo.remove(c)

    # 3. board pose of each view in the reference frame, from the camera that sees most corners
    views = sorted({v for c in names for v in obs[c]}, key=str)
    T_rb0 = {}
    for v in views:
        c = max((c for c in names if v in obs[c]), key=lambda c: obs[c][v].n)
        T_rb0[v] = compose(invert(T_cam_ref[c]), T_cb[c][v])

    # 4. bundle adjustment
    problem = _Problem(names, reference, cameras, obs, views, refine_intrinsics)
    x0 = problem.pack(T_cam_ref, T_rb0, cameras)
    cost0 = float(0.5 * np.sum(problem.residuals(x0) ** 2))
    sol = least_squares(problem.residuals, x0, jac_sparsity=problem.sparsity(), loss=loss, f_scale=f_scale_px,
                        x_scale="jac", method="trf", xtol=1e-10, ftol=1e-7, gtol=1e-10, max_nfev=200)
    T_cam, T_rb, cams = problem.unpack(sol.x)
    residuals = {c: {} for c in names}
    for c in names:
        for v, o in obs[c].items():
            residuals[c][v] = residuals_px(cams[c], compose(T_cam[c], T_rb[v]), o)
    for c in names:
        per_view = {v: rms_px(r) for v, r in residuals[c].items()}
        med = float(np.median(list(per_view.values())))
        for v, r in per_view.items():
            if r > 5 * med and r > 1.0:
                warnings.append(f"{c}: view {v} has RMS {r:.2f} px, {r / med:.0f}x the median: check its detection")
    if not sol.success:
        warnings.append(f"bundle adjustment stopped early: {sol.message}")
    history = {"initial_cost": cost0, "final_cost": float(sol.cost), "nfev": int(sol.nfev)}
    return RigResult(reference, cams, T_cam, T_pnp, T_rb, residuals, warnings, excluded, history)


class _Problem:
    """Parameter packing and residuals of the rig bundle adjustment."""

    def __init__(self, names, reference, cameras, obs, views, refine_intrinsics):
        self.names = names
        self.reference = reference
        self.movable = [c for c in names if c != reference]
        self.views = views
        self.view_index = {v: i for i, v in enumerate(views)}
        self.cameras = cameras
        self.refine = refine_intrinsics
        self.n_intr = {c: (4 + len(cameras[c].coeffs)) if refine_intrinsics else 0 for c in names}
        # flatten observations per camera
        self.data = {}
        for c in names:
            vi, obj, img = [], [], []
            for v, o in obs[c].items():
                vi.append(np.full(o.n, self.view_index[v]))
                obj.append(o.object_points)
                img.append(o.image_points)
            self.data[c] = (np.concatenate(vi), np.concatenate(obj), np.concatenate(img))
        # parameter offsets
        off = 0
        self.off_ext = {}
        for c in self.movable:
            self.off_ext[c] = off
            off += 6
        self.off_view = off
        off += 6 * len(views)
        self.off_intr = {}
        for c in names:
            self.off_intr[c] = off
            off += self.n_intr[c]
        self.n_params = off

    def pack(self, T_cam_ref, T_rb, cameras):
        x = np.zeros(self.n_params)
        for c in self.movable:
            x[self.off_ext[c]:self.off_ext[c] + 3] = rotvec_from_matrix(T_cam_ref[c][:3, :3])
            x[self.off_ext[c] + 3:self.off_ext[c] + 6] = T_cam_ref[c][:3, 3]
        for i, v in enumerate(self.views):
            o = self.off_view + 6 * i
            x[o:o + 3] = rotvec_from_matrix(T_rb[v][:3, :3])
            x[o + 3:o + 6] = T_rb[v][:3, 3]
        for c in self.names:
            if self.n_intr[c]:
                cam = cameras[c]
                x[self.off_intr[c]:self.off_intr[c] + self.n_intr[c]] = [cam.fx, cam.fy, cam.cx, cam.cy, *cam.coeffs]
        return x

    def _camera(self, c, x):
        cam = self.cameras[c]
        if not self.n_intr[c]:
            return cam
        p = x[self.off_intr[c]:self.off_intr[c] + self.n_intr[c]]
        return CameraModel(cam.width, cam.height, p[0], p[1], p[2], p[3], cam.distortion, tuple(p[4:]))

    def _ext(self, c, x):
        if c == self.reference:
            return np.eye(3), np.zeros(3)
        o = self.off_ext[c]
        return matrix_from_rotvec(x[o:o + 3]), x[o + 3:o + 6]

    def unpack(self, x):
        T_cam = {c: make_pose(*self._ext(c, x)) for c in self.names}
        T_rb = {}
        for i, v in enumerate(self.views):
            o = self.off_view + 6 * i
            T_rb[v] = make_pose(matrix_from_rotvec(x[o:o + 3]), x[o + 3:o + 6])
        cams = {c: self._camera(c, x) for c in self.names}
        return T_cam, T_rb, cams

    def residuals(self, x):
        V = len(self.views)
        vp = x[self.off_view:self.off_view + 6 * V].reshape(V, 6)
        R_v = matrix_from_rotvec(vp[:, :3])
        t_v = vp[:, 3:]
        out = []
        for c in self.names:
            vi, obj, img = self.data[c]
            R_c, t_c = self._ext(c, x)
            p_ref = np.einsum("nij,nj->ni", R_v[vi], obj) + t_v[vi]
            p_cam = p_ref @ R_c.T + t_c
            try:
                cam = self._camera(c, x)
            except InputError:  # a step to a non-positive focal length: reject it
                out.append(np.full(2 * len(vi), _REJECT_PX))
                continue
            out.append((cam.project(p_cam) - img).ravel())
        r = np.concatenate(out)
        return np.where(np.isfinite(r), r, _REJECT_PX)

    def sparsity(self):
        from scipy.sparse import lil_matrix

        rows = sum(2 * len(self.data[c][0]) for c in self.names)
        S = lil_matrix((rows, self.n_params), dtype=np.int8)
        r0 = 0
        for c in self.names:
            vi = self.data[c][0]
            n = len(vi)
            rr = r0 + np.arange(2 * n)
            pt = np.repeat(np.arange(n), 2)
            for k in range(6):
                S[rr, self.off_view + 6 * vi[pt] + k] = 1
            if c != self.reference:
                for k in range(6):
                    S[rr, self.off_ext[c] + k] = 1
            for k in range(self.n_intr[c]):
                S[rr, self.off_intr[c] + k] = 1
            r0 += 2 * n
        return S


# -------------------------------------------------------------- comparisons


def transfer_errors(obs_src: Observation, obs_dst: Observation, cam_src: CameraModel, cam_dst: CameraModel,
                    T_dst_src: np.ndarray) -> np.ndarray:
    """(N, 2) errors [px] of a board seen by two cameras, transferred from one to the other.

    The board pose is found by PnP in the source camera, carried to the
    destination camera by ``T_dst_src`` and projected there; errors are
    ``projected - detected`` on the corners both views share (the paper's
    Fig. 2a measure for depth -> RGB).
    """
    ids_common, i_src, i_dst = np.intersect1d(obs_src.ids, obs_dst.ids, return_indices=True)
    if len(ids_common) < 4:
        raise InputError(obs_dst.name, f"shares {len(ids_common)} corners with {obs_src.name} (need 4)")
    T_src_board = board_pose(cam_src, obs_src)
    T_dst_board = compose(np.asarray(T_dst_src), T_src_board)
    pts = obs_dst.object_points[i_dst] @ T_dst_board[:3, :3].T + T_dst_board[:3, 3]
    return cam_dst.project(pts) - obs_dst.image_points[i_dst]





def transfer_rms_per_view(obs_src: dict, obs_dst: dict, cam_src: CameraModel, cam_dst: CameraModel,
                          T_dst_src: np.ndarray) -> dict:
    """{view: RMS [px]} of ``transfer_errors`` over the views both cameras saw
    (e.g. a held-out set, to compare the factory calibration with ours)."""
    shared = sorted(set(obs_src) & set(obs_dst), key=str)
    if not shared:
        raise InputError("views", "no view is seen by both cameras")
    return {v: rms_px(transfer_errors(obs_src[v], obs_dst[v], cam_src, cam_dst, T_dst_src)) for v in shared}

__all__ = ["RigResult", "average_pose", "calibrate_rig", "transfer_errors", "transfer_rms_per_view"]
