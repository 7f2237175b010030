"""The synthetic calibration rig is the default rig (rgbde.rig) plus a named build error, not a rig of its own."""

import dataclasses

import numpy as np

from rgbde.calib.synthetic import AS_BUILT, NOMINAL, BuildError, default_cameras, default_extrinsics
from rgbde.geometry import compose, invert, rotation_error_deg
from rgbde.rig import default_depth_camera, default_rig, default_T_rgb_depth


def test_without_build_error_the_synthetic_rig_is_the_default_rig():
    rig = default_rig()
    cams = default_cameras(build_error=NOMINAL)
    assert cams == {"depth": default_depth_camera(), "rgb": rig.rgb_camera, "event": rig.event_camera}
    T = default_extrinsics(build_error=NOMINAL)
    np.testing.assert_array_equal(T["rgb"], default_T_rgb_depth())
    T_event_rgb = compose(T["event"], invert(T["rgb"]))
    np.testing.assert_allclose(T_event_rgb, rig.T_event_rgb, atol=1e-12)


def test_the_build_error_is_what_separates_the_truth_from_the_default_rig():
    """The truth the calibration tests recover (unchanged numbers), and where each number comes from."""
    rig = default_rig()
    cams = default_cameras()
    assert default_cameras(build_error=AS_BUILT) == cams
    event, rgb = cams["event"], cams["rgb"]
    assert (event.fx, event.fy, event.cx, event.cy) == (262.4, 262.1, 171.3, 131.2)
    assert (event.distortion, event.coeffs) == ("k1k2", (-0.31, 0.11))
    assert (rgb.fx, rgb.fy, rgb.cx, rgb.cy) == (611.8, 611.9, 639.3, 365.9)
    assert cams["depth"].distortion == rgb.distortion == "5"
    nominal = rig.event_camera
    dfx, dfy, dcx, dcy = AS_BUILT.intrinsics_px["event"]
    assert (nominal.fx + dfx, nominal.fy + dfy, nominal.cx + dcx, nominal.cy + dcy) == (262.4, 262.1, 171.3, 131.2)
    # The DAVIS's mount: 5 mm and about half a degree from the drawing.
    T = default_extrinsics()
    T_event_rgb = compose(T["event"], invert(T["rgb"]))
    assert 0.4 < rotation_error_deg(T_event_rgb, rig.T_event_rgb) < 0.6
    centre_built = -T_event_rgb[:3, :3].T @ T_event_rgb[:3, 3]
    centre_nominal = -rig.T_event_rgb[:3, :3].T @ rig.T_event_rgb[:3, 3]
    np.testing.assert_allclose(centre_built - centre_nominal, AS_BUILT.event_mount_offset_m, atol=1e-12)


def test_a_build_error_leaves_its_inputs_alone_and_names_only_what_it_changes():
    rig = default_rig()
    before = dataclasses.replace(rig.event_camera)
    only_event = BuildError(intrinsics_px={"event": (1.0, 0.0, 0.0, 0.0)}, distortion={})
    cams = default_cameras(build_error=only_event)
    assert rig.event_camera == before
    assert cams["event"].fx == rig.event_camera.fx + 1.0 and cams["event"].distortion == "none"
    assert cams["rgb"] == rig.rgb_camera and cams["depth"] == default_depth_camera()
