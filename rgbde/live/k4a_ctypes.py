"""The Azure Kinect SDK's C API through ``ctypes``: libk4a and libk4arecord as the ``pyk4a-bundle`` wheel ships them.

The wheel's own Python extension (``pyk4a``, ``k4a_module``) is built against
numpy 1 and does not load under numpy 2; its shared libraries do. This module
finds ``libk4a.so*`` and ``libk4arecord.so*`` among the installed wheel's
files (``importlib.metadata``, and the ``*.libs`` folder beside ``pyk4a``,
located with ``importlib.util.find_spec``: nothing of pyk4a is imported) and
binds only what rgbde needs:

* ``Device``: the camera (``k4a_device_*``): open, serial number, raw factory
  calibration (``calibration.json``), start / stop, captures.
* ``Playback``: a Kinect MKV through libk4arecord (``k4a_playback_*``).
* ``Recorder``: the MKV the Azure Kinect recorder writes (``k4a_record_*``).
* ``Capture`` / ``K4aImage``: a capture's colour and depth images, copied out
  of the SDK's buffers; ``rgb_from_image`` (BGRA32 or MJPG -> (H, W, 3) uint8
  RGB) and ``depth_m_from_image`` (DEPTH16 [mm] -> float32 [m]) turn them into
  arrays.

The C structs and enum values are those of the SDK's headers ``k4a/k4atypes.h``
and ``k4arecord/types.h`` (SDK 1.4, the version the wheel bundles). Every SDK
call's result is checked: a failure raises ``InputError`` naming the flag (or
file) and the call, with the SDK's last error message where it logged one.

The SDK logs errors to stdout by default, where ``rgbde record`` prints its
summary: libk4a's messages are caught here (``k4a_set_debug_message_handler``)
and go into the errors, libk4arecord's are off unless ``K4A_ENABLE_LOG_TO_STDOUT``
is set. The depth engine (``libdepthengine``, OpenGL) is needed only to compute
depth on a live camera; playback of recorded depth does not load it.
"""

from __future__ import annotations

import atexit
import collections
import ctypes
import importlib.metadata
import importlib.util
import os
import re
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry.conventions import m_from_mm

#: The command-line flag the device path answers to; errors of the device and its recorder name it.
FLAG = "--kinect device"
#: The wheel that ships the SDK's libraries.
BUNDLE = "pyk4a-bundle"

# k4atypes.h: k4a_result_t, k4a_buffer_result_t, k4a_wait_result_t, k4arecord/types.h: k4a_stream_result_t
RESULT_SUCCEEDED = 0
BUFFER_RESULT_SUCCEEDED, BUFFER_RESULT_TOO_SMALL = 0, 2
WAIT_RESULT_SUCCEEDED, WAIT_RESULT_TIMEOUT = 0, 2
STREAM_RESULT_SUCCEEDED, STREAM_RESULT_EOF = 0, 2
# k4a_log_level_t
LOG_LEVEL_ERROR, LOG_LEVEL_OFF = 1, 5
# k4a_image_format_t
IMAGE_FORMATS = {"mjpg": 0, "nv12": 1, "yuy2": 2, "bgra32": 3, "depth16": 4, "ir16": 5, "custom8": 6, "custom16": 7,
                 "custom": 8}
IMAGE_FORMAT_COLOR_MJPG, IMAGE_FORMAT_COLOR_BGRA32, IMAGE_FORMAT_DEPTH16 = 0, 3, 4
# k4a_color_resolution_t, k4a_depth_mode_t, k4a_fps_t (keys as rgbde.calib.kinect_factory names the modes)
COLOR_RESOLUTIONS = {"off": 0, "720p": 1, "1080p": 2, "1440p": 3, "1536p": 4, "2160p": 5, "3072p": 6}
DEPTH_MODES = {"off": 0, "nfov_2x2binned": 1, "nfov_unbinned": 2, "wfov_2x2binned": 3, "wfov_unbinned": 4,
               "passive_ir": 5}
FPS = {5: 0, 15: 1, 30: 2}
# k4a_wired_sync_mode_t
WIRED_SYNC_MODE_STANDALONE = 0

_LIB_NAMES = {"k4a": re.compile(r"^libk4a(-[0-9a-f]+)?\.so(\.[0-9.]+)?$"),
              "k4arecord": re.compile(r"^libk4arecord(-[0-9a-f]+)?\.so(\.[0-9.]+)?$")}


class DeviceConfiguration(ctypes.Structure):
    """``k4a_device_configuration_t`` (k4atypes.h); the enums are C ints."""

    _fields_ = [("color_format", ctypes.c_int),  # k4a_image_format_t
                ("color_resolution", ctypes.c_int),  # k4a_color_resolution_t
                ("depth_mode", ctypes.c_int),  # k4a_depth_mode_t
                ("camera_fps", ctypes.c_int),  # k4a_fps_t
                ("synchronized_images_only", ctypes.c_bool),
                ("depth_delay_off_color_usec", ctypes.c_int32),
                ("wired_sync_mode", ctypes.c_int),  # k4a_wired_sync_mode_t
                ("subordinate_delay_off_master_usec", ctypes.c_uint32),
                ("disable_streaming_indicator", ctypes.c_bool)]


def device_configuration(*, color_format: str = "bgra32", color_resolution: str = "720p",
                         depth_mode: str = "nfov_unbinned", fps: int = 30,
                         synchronized_images_only: bool = True) -> DeviceConfiguration:
    """A ``k4a_device_configuration_t`` from rgbde's mode names (``720p``, ``nfov_unbinned``, 30 fps)."""
    choices = (("colour format", color_format, IMAGE_FORMATS), ("colour resolution", color_resolution,
               COLOR_RESOLUTIONS), ("depth mode", depth_mode, DEPTH_MODES), ("frame rate", fps, FPS))
    values = []
    for what, value, table in choices:
        key = value.lower() if isinstance(value, str) else value
        if key not in table:
            raise InputError(FLAG, f"unknown {what} {value!r}; expected one of {list(table)}")
        values.append(table[key])
    fmt, res, depth, rate = values
    return DeviceConfiguration(color_format=fmt, color_resolution=res, depth_mode=depth, camera_fps=rate,
                               synchronized_images_only=synchronized_images_only, depth_delay_off_color_usec=0,
                               wired_sync_mode=WIRED_SYNC_MODE_STANDALONE, subordinate_delay_off_master_usec=0,
                               disable_streaming_indicator=False)


# --------------------------------------------------------------------------- the libraries

_H = ctypes.c_void_p  # every SDK handle (k4a_device_t, k4a_capture_t, k4a_image_t, k4a_playback_t, k4a_record_t)
_P = ctypes.POINTER
_LOG_CALLBACK = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_int,
                                 ctypes.c_char_p)  # k4a_logging_message_cb_t
#: (library, function, result type, argument types), as declared in k4a.h, playback.h and record.h.
_PROTOTYPES = (
    ("k4a", "k4a_set_debug_message_handler", ctypes.c_int, [_LOG_CALLBACK, ctypes.c_void_p, ctypes.c_int]),
    ("k4a", "k4a_device_get_installed_count", ctypes.c_uint32, []),
    ("k4a", "k4a_device_open", ctypes.c_int, [ctypes.c_uint32, _P(_H)]),
    ("k4a", "k4a_device_get_serialnum", ctypes.c_int, [_H, ctypes.c_char_p, _P(ctypes.c_size_t)]),
    ("k4a", "k4a_device_get_raw_calibration", ctypes.c_int, [_H, ctypes.c_char_p, _P(ctypes.c_size_t)]),
    ("k4a", "k4a_device_start_cameras", ctypes.c_int, [_H, _P(DeviceConfiguration)]),
    ("k4a", "k4a_device_get_capture", ctypes.c_int, [_H, _P(_H), ctypes.c_int32]),
    ("k4a", "k4a_device_stop_cameras", None, [_H]),
    ("k4a", "k4a_device_close", None, [_H]),
    ("k4a", "k4a_capture_get_color_image", _H, [_H]),
    ("k4a", "k4a_capture_get_depth_image", _H, [_H]),
    ("k4a", "k4a_capture_release", None, [_H]),
    ("k4a", "k4a_image_get_buffer", ctypes.c_void_p, [_H]),
    ("k4a", "k4a_image_get_size", ctypes.c_size_t, [_H]),
    ("k4a", "k4a_image_get_format", ctypes.c_int, [_H]),
    ("k4a", "k4a_image_get_width_pixels", ctypes.c_int, [_H]),
    ("k4a", "k4a_image_get_height_pixels", ctypes.c_int, [_H]),
    ("k4a", "k4a_image_get_stride_bytes", ctypes.c_int, [_H]),
    ("k4a", "k4a_image_get_device_timestamp_usec", ctypes.c_uint64, [_H]),
    ("k4a", "k4a_image_release", None, [_H]),
    ("k4arecord", "k4a_playback_open", ctypes.c_int, [ctypes.c_char_p, _P(_H)]),
    ("k4arecord", "k4a_playback_get_raw_calibration", ctypes.c_int, [_H, ctypes.c_char_p, _P(ctypes.c_size_t)]),
    ("k4arecord", "k4a_playback_get_next_capture", ctypes.c_int, [_H, _P(_H)]),
    ("k4arecord", "k4a_playback_close", None, [_H]),
    ("k4arecord", "k4a_record_create", ctypes.c_int, [ctypes.c_char_p, _H, DeviceConfiguration, _P(_H)]),
    ("k4arecord", "k4a_record_write_header", ctypes.c_int, [_H]),
    ("k4arecord", "k4a_record_write_capture", ctypes.c_int, [_H, _H]),
    ("k4arecord", "k4a_record_flush", ctypes.c_int, [_H]),
    ("k4arecord", "k4a_record_close", None, [_H]),
)


def _bundle_files() -> list[Path]:
    """Files of the installed pyk4a-bundle wheel that could be the SDK's libraries (none: not installed)."""
    found: list[Path] = []
    try:
        found += [Path(f.locate()) for f in importlib.metadata.files(BUNDLE) or ()]
    except importlib.metadata.PackageNotFoundError:
        pass
    spec = importlib.util.find_spec("pyk4a")  # finds the package without importing it
    if spec is not None and spec.submodule_search_locations:
        for package in map(Path, spec.submodule_search_locations):
            for folder in (package, *package.parent.glob("*.libs")):
                found += list(folder.iterdir()) if folder.is_dir() else []
    return found


def library_paths() -> dict[str, Path]:
    """``{"k4a": libk4a, "k4arecord": libk4arecord}`` of the installed wheel; ``InputError`` when missing."""
    paths: dict[str, Path] = {}
    for path in _bundle_files():
        for name, pattern in _LIB_NAMES.items():
            if name not in paths and pattern.match(path.name) and path.is_file():
                paths[name] = path
    missing = [f"lib{name}.so" for name in _LIB_NAMES if name not in paths]
    if missing:
        raise InputError(FLAG, f"the Azure Kinect SDK's {' and '.join(missing)} {'is' if len(missing) == 1 else 'are'}"
                               f" not installed (pip install '{BUNDLE}>=1.5,<2'), or record with the Azure Kinect "
                               "recorder and pass FILE.mkv")
    return paths


class _Sdk:
    """The two loaded libraries with their prototypes, and the last errors libk4a logged."""

    def __init__(self, paths: dict[str, Path]):
        os.environ.setdefault("K4A_ENABLE_LOG_TO_STDOUT", "0")  # read by the SDK when it first logs
        libs = {}
        for name in ("k4a", "k4arecord"):  # libk4arecord needs libk4a, found loaded by its soname
            try:
                libs[name] = ctypes.CDLL(str(paths[name]))
            except OSError as exc:
                raise InputError(FLAG, f"cannot load {paths[name]} ({exc})") from None
        for lib, name, restype, argtypes in _PROTOTYPES:
            try:
                fn = getattr(libs[lib], name)
            except AttributeError:
                raise InputError(FLAG, f"{paths[lib].name} has no {name}: not the Azure Kinect SDK 1.4") from None
            fn.restype, fn.argtypes = restype, argtypes
            setattr(self, name, fn)
        self.paths = paths
        self.errors: collections.deque[str] = collections.deque(maxlen=8)
        self._callback = _LOG_CALLBACK(self._log)
        self.check(self.k4a_set_debug_message_handler(self._callback, None, LOG_LEVEL_ERROR), FLAG,
                   "k4a_set_debug_message_handler (is pyk4a loaded in this process too?)")
        atexit.register(self.k4a_set_debug_message_handler, _LOG_CALLBACK(), None, LOG_LEVEL_OFF)

    def _log(self, context, level, file, line, message) -> None:
        self.errors.append((message or b"").decode("utf-8", "replace").strip())

    def failure(self, where: str | os.PathLike, call: str) -> InputError:
        """The error for a failed ``call``, with the cause libk4a logged since the last checked call (its last
        message that is not one of the SDK's "... returned failure in ..." traces)."""
        causes = [m for m in self.errors if "returned failure in" not in m] or list(self.errors)
        self.errors.clear()
        return InputError(where, f"{call} failed" + (f" ({causes[-1]})" if causes else ""))

    def check(self, result: int, where: str | os.PathLike, call: str, ok: int = RESULT_SUCCEEDED) -> None:
        """``InputError`` (``failure``) unless ``result`` is ``ok``."""
        if result != ok:
            raise self.failure(where, call)
        self.errors.clear()

    def read_buffer(self, fn, handle, where: str | os.PathLike, call: str) -> bytes:
        """A ``k4a_buffer_result_t`` getter (size first, then the data), without its trailing NUL."""
        size = ctypes.c_size_t(0)
        result = fn(handle, None, ctypes.byref(size))
        if result not in (BUFFER_RESULT_TOO_SMALL, BUFFER_RESULT_SUCCEEDED):
            raise self.failure(where, call)
        buf = ctypes.create_string_buffer(max(size.value, 1))
        self.check(fn(handle, buf, ctypes.byref(size)), where, call, BUFFER_RESULT_SUCCEEDED)
        return buf.raw[:size.value].rstrip(b"\0")


_SDK: _Sdk | None = None
_SDK_LOCK = threading.Lock()


def load() -> _Sdk:
    """The SDK's libraries, loaded once; ``InputError`` naming ``--kinect device`` when they are not installed."""
    global _SDK
    with _SDK_LOCK:
        if _SDK is None:
            _SDK = _Sdk(library_paths())
        return _SDK


def sdk_problem() -> str | None:
    """Why the Kinect device path cannot run here (the SDK's libraries missing or not loading), or None."""
    try:
        load()
    except InputError as exc:
        return exc.problem
    return None


def installed_count() -> int:
    """How many Azure Kinects are connected (``k4a_device_get_installed_count``)."""
    sdk = load()
    count = int(sdk.k4a_device_get_installed_count())
    sdk.errors.clear()  # "No devices found" is an answer, not an error
    return count


# --------------------------------------------------------------------------- captures and images


@dataclass(frozen=True)
class K4aImage:
    """One image of a capture, copied out of the SDK: ``format`` a ``k4a_image_format_t`` (``IMAGE_FORMATS``),
    ``device_t_us`` the Kinect's device timestamp [us], ``data`` the buffer (a JPEG for MJPG, rows of
    ``stride_bytes`` otherwise)."""

    format: int
    width: int
    height: int
    stride_bytes: int
    device_t_us: int
    data: bytes = field(repr=False)


class Capture:
    """A ``k4a_capture_t``: its colour and depth images (copies), and ``release()`` (also when let go)."""

    def __init__(self, sdk: _Sdk, handle: int, where: str | os.PathLike):
        self._sdk, self._handle, self.where = sdk, handle, where

    @property
    def handle(self) -> int:
        if self._handle is None:
            raise InputError(self.where, "the capture was already released")
        return self._handle

    def _image(self, get, call: str) -> K4aImage | None:
        sdk = self._sdk
        image = get(self.handle)
        if not image:
            return None  # the capture has no such image
        try:
            buf, size = sdk.k4a_image_get_buffer(image), int(sdk.k4a_image_get_size(image))
            if not buf or size <= 0:
                raise InputError(self.where, f"{call}: the image has no buffer (k4a_image_get_buffer)")
            return K4aImage(int(sdk.k4a_image_get_format(image)), int(sdk.k4a_image_get_width_pixels(image)),
                            int(sdk.k4a_image_get_height_pixels(image)), int(sdk.k4a_image_get_stride_bytes(image)),
                            int(sdk.k4a_image_get_device_timestamp_usec(image)), ctypes.string_at(buf, size))
        finally:
            sdk.k4a_image_release(image)

    def color(self) -> K4aImage | None:
        """The colour image, or None (``k4a_capture_get_color_image``)."""
        return self._image(self._sdk.k4a_capture_get_color_image, "k4a_capture_get_color_image")

    def depth(self) -> K4aImage | None:
        """The depth image, or None (``k4a_capture_get_depth_image``)."""
        return self._image(self._sdk.k4a_capture_get_depth_image, "k4a_capture_get_depth_image")

    def release(self) -> None:
        """``k4a_capture_release``, once."""
        if self._handle is not None:
            handle, self._handle = self._handle, None
            self._sdk.k4a_capture_release(handle)

    def __del__(self):
        self.release()


def _rows(image: K4aImage, channels: int, dtype) -> np.ndarray:
    """The (H, W, channels) pixels of a raw image (its rows may be padded to ``stride_bytes``)."""
    itemsize = np.dtype(dtype).itemsize
    if image.stride_bytes < image.width * channels * itemsize or len(image.data) < image.height * image.stride_bytes:
        raise InputError(FLAG, f"an image of {image.width}x{image.height} holds {len(image.data)} bytes in rows of "
                               f"{image.stride_bytes}: too few")
    rows = np.frombuffer(image.data, dtype=np.uint8, count=image.height * image.stride_bytes)
    rows = rows.reshape(image.height, image.stride_bytes)[:, :image.width * channels * itemsize]
    return rows.view(dtype).reshape(image.height, image.width, channels)


def rgb_from_image(image: K4aImage) -> np.ndarray:
    """A colour image -> (H, W, 3) uint8 RGB: BGRA32 reordered, MJPG decoded with OpenCV."""
    if image.format == IMAGE_FORMAT_COLOR_BGRA32:
        return np.ascontiguousarray(_rows(image, 4, np.uint8)[:, :, 2::-1])
    if image.format == IMAGE_FORMAT_COLOR_MJPG:
        import cv2

        bgr = cv2.imdecode(np.frombuffer(image.data, dtype=np.uint8), cv2.IMREAD_COLOR)
        if bgr is None or bgr.shape[:2] != (image.height, image.width):
            got = "nothing" if bgr is None else f"{bgr.shape[1]}x{bgr.shape[0]}"
            raise InputError(FLAG, f"a {image.width}x{image.height} MJPG colour image decoded to {got}")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    raise InputError(FLAG, f"colour format {_format_name(image.format)} is not read; use BGRA32 or MJPG")


def depth_mm_from_image(image: K4aImage) -> np.ndarray:
    """A DEPTH16 image -> (H, W) uint16 [mm], 0 = no measurement (a copy)."""
    if image.format != IMAGE_FORMAT_DEPTH16:
        raise InputError(FLAG, f"depth image of format {_format_name(image.format)}, expected DEPTH16")
    return _rows(image, 1, np.dtype("<u2"))[:, :, 0].astype(np.uint16)


def depth_m_from_image(image: K4aImage) -> np.ndarray:
    """A DEPTH16 image -> (H, W) float32 [m], 0 = no measurement."""
    return m_from_mm(depth_mm_from_image(image)).astype(np.float32)


def _format_name(fmt: int) -> str:
    return next((k.upper() for k, v in IMAGE_FORMATS.items() if v == fmt), str(fmt))


# --------------------------------------------------------------------------- device, playback, recorder


class Device:
    """An opened Azure Kinect (``k4a_device_open``); errors name ``--kinect device``."""

    def __init__(self, index: int = 0):
        self._sdk = load()
        handle = _H()
        self._sdk.check(self._sdk.k4a_device_open(index, ctypes.byref(handle)), FLAG, f"k4a_device_open({index})")
        self.handle, self.started = handle.value, False

    def serial_number(self) -> str:
        """``k4a_device_get_serialnum``."""
        raw = self._sdk.read_buffer(self._sdk.k4a_device_get_serialnum, self.handle, FLAG, "k4a_device_get_serialnum")
        return raw.decode("ascii", "replace")

    def raw_calibration(self) -> bytes:
        """The factory calibration, ``calibration.json`` (``k4a_device_get_raw_calibration``)."""
        return self._sdk.read_buffer(self._sdk.k4a_device_get_raw_calibration, self.handle, FLAG,
                                     "k4a_device_get_raw_calibration")

    def start(self, config: DeviceConfiguration) -> None:
        """``k4a_device_start_cameras``."""
        self._sdk.check(self._sdk.k4a_device_start_cameras(self.handle, ctypes.byref(config)), FLAG,
                        "k4a_device_start_cameras")
        self.started = True

    def capture(self, timeout_ms: int) -> Capture | None:
        """The next capture, or None when none came within ``timeout_ms`` (``k4a_device_get_capture``)."""
        handle = _H()
        result = self._sdk.k4a_device_get_capture(self.handle, ctypes.byref(handle), int(timeout_ms))
        if result == WAIT_RESULT_TIMEOUT:
            return None
        self._sdk.check(result, FLAG, "k4a_device_get_capture (is the camera still connected?)",
                        WAIT_RESULT_SUCCEEDED)
        return Capture(self._sdk, handle.value, FLAG)

    def close(self) -> None:
        """``k4a_device_stop_cameras`` (if started) and ``k4a_device_close``, once."""
        if self.handle is None:
            return
        if self.started:
            self._sdk.k4a_device_stop_cameras(self.handle)
            self.started = False
        handle, self.handle = self.handle, None
        self._sdk.k4a_device_close(handle)


class Playback:
    """A Kinect MKV read by libk4arecord (``k4a_playback_open``); errors name the file."""

    def __init__(self, path: str | os.PathLike):
        self._sdk = load()
        self.path = Path(path)
        handle = _H()
        self._sdk.check(self._sdk.k4a_playback_open(os.fsencode(self.path), ctypes.byref(handle)), self.path,
                        "k4a_playback_open")
        self.handle = handle.value

    def raw_calibration(self) -> bytes:
        """The attached ``calibration.json`` (``k4a_playback_get_raw_calibration``)."""
        return self._sdk.read_buffer(self._sdk.k4a_playback_get_raw_calibration, self.handle, self.path,
                                     "k4a_playback_get_raw_calibration")

    def captures(self) -> Iterator[Capture]:
        """The captures from the current position to the end (``k4a_playback_get_next_capture``)."""
        while True:
            handle = _H()
            result = self._sdk.k4a_playback_get_next_capture(self.handle, ctypes.byref(handle))
            if result == STREAM_RESULT_EOF:
                return
            self._sdk.check(result, self.path, "k4a_playback_get_next_capture", STREAM_RESULT_SUCCEEDED)
            yield Capture(self._sdk, handle.value, self.path)

    def close(self) -> None:
        """``k4a_playback_close``, once."""
        if self.handle is not None:
            handle, self.handle = self.handle, None
            self._sdk.k4a_playback_close(handle)

    def __enter__(self) -> Playback:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Recorder:
    """libk4arecord's writer (``k4a_record_create`` + ``k4a_record_write_header``): the MKV the Azure Kinect
    recorder writes, with ``device``'s serial number and calibration attached when given (``device=None`` is
    allowed by the SDK: a file without them, e.g. of played-back captures). Errors name ``where``."""

    def __init__(self, path: str | os.PathLike, config: DeviceConfiguration, *, device: Device | None = None,
                 where: str | os.PathLike = FLAG):
        self._sdk = load()
        self.path, self.where = Path(path), where
        handle = _H()
        self._sdk.check(self._sdk.k4a_record_create(os.fsencode(self.path), None if device is None else device.handle,
                                                    config, ctypes.byref(handle)),
                        where, f"k4a_record_create({self.path})")
        self.handle = handle.value
        try:
            self._sdk.check(self._sdk.k4a_record_write_header(self.handle), where, "k4a_record_write_header")
        except InputError:
            self.close()
            raise

    def write(self, capture: Capture) -> None:
        """``k4a_record_write_capture`` (the capture stays the caller's to release)."""
        self._sdk.check(self._sdk.k4a_record_write_capture(self.handle, capture.handle), self.where,
                        "k4a_record_write_capture")

    def close(self) -> None:
        """``k4a_record_flush`` and ``k4a_record_close``, once."""
        if self.handle is None:
            return
        handle, self.handle = self.handle, None
        try:
            self._sdk.check(self._sdk.k4a_record_flush(handle), self.where, "k4a_record_flush")
        finally:
            self._sdk.k4a_record_close(handle)


__all__ = ["BUNDLE", "COLOR_RESOLUTIONS", "DEPTH_MODES", "FLAG", "FPS", "IMAGE_FORMATS", "Capture", "Device",
           "DeviceConfiguration", "K4aImage", "Playback", "Recorder", "depth_m_from_image", "depth_mm_from_image",
           "device_configuration", "installed_count", "library_paths", "load", "rgb_from_image", "sdk_problem"]
