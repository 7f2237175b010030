"""Serve recorded events as a DV TCP stream (``dv.io.NetworkWriter``), at their recorded rate.

``python -m rgbde.live.serve EVENTS --port 7777`` plays an event file (any
``rgbde.recordings.open_events`` reads: .aedat4, .h5 including rgbde
sequences, .txt, .npz) to the first client that connects, in packets of
``--packet-us``, as DV's "Network TCP server" output would: what
``rgbde track --live --events tcp://127.0.0.1:7777`` and ``rgbde record`` read.
The localhost tests use it; a user can use it to try the live path without a
camera. ``--stop-after-us`` ends the stream early (the server goes away, as a
camera that is unplugged).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from rgbde.geometry.conventions import s_from_us


def serve_events(path, *, host: str = "127.0.0.1", port: int, speed: float = 1.0, packet_us: int = 1000,
                 stop_after_us: int | None = None, sensor_size: tuple[int, int] | None = None,
                 client_timeout_s: float = 300.0, log=print, exit_process: bool = False) -> int:
    """Serve the events of ``path`` to the first client; returns the number of events sent.

    ``exit_process``: end the process when done, without destroying the writer
    (dv-processing's ``NetworkWriter`` can block in its destructor once its
    client has gone; the stream is complete and flushed by then).
    """
    import dv_processing as dv

    from rgbde.recordings.event_files import open_events
    from rgbde.live.sources import dv_store

    source = open_events(path, sensor_size=sensor_size)
    size = getattr(source, "sensor_size", None) or sensor_size
    if size is None:
        from rgbde.io import load_sequence

        with load_sequence(path) as seq:
            size = seq.event_camera.size
    t0, t1 = source.t_range
    if stop_after_us is not None:
        t1 = min(t1, t0 + int(stop_after_us))
    stream = dv.io.Stream.EventStream(0, "events", "rgbde_replay", tuple(int(v) for v in size))
    writer = dv.io.NetworkWriter(host, int(port), stream)
    log(f"serving {path} on tcp://{host}:{port}", flush=True)
    deadline = time.perf_counter() + client_timeout_s
    while writer.getClientCount() == 0:
        if time.perf_counter() > deadline:
            log("no client connected", flush=True)
            return 0
        time.sleep(0.005)
    sent = 0
    wall0 = time.perf_counter()
    chunk_us = max(int(packet_us), 200_000)  # read the file in 200 ms windows, send it in packets
    chunk, chunk_end = None, None
    for a in range(int(t0), int(t1) + 1, int(packet_us)):
        b = min(a + int(packet_us), int(t1) + 1)
        if chunk is None or b > chunk_end:
            chunk_end = min(a + chunk_us, int(t1) + 1)
            chunk = np.asarray(source.window(a, chunk_end))
        delay = wall0 + s_from_us(b - t0) / speed - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        lo, hi = np.searchsorted(chunk["t"], [a, b], side="left")
        if hi > lo:
            writer.writeEvents(dv_store(chunk[lo:hi]))
            sent += int(hi - lo)
        if writer.getClientCount() == 0:
            break
    while writer.getQueuedPacketCount() > 0 and writer.getClientCount() > 0:
        time.sleep(0.005)
    time.sleep(0.05)
    log(f"sent {sent} events", flush=True)
    if exit_process:
        sys.stdout.flush()
        os._exit(0)
    return sent


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m rgbde.live.serve", description=__doc__.split("\n\n")[0])
    p.add_argument("events", help="event file or rgbde sequence")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--packet-us", type=int, default=1000)
    p.add_argument("--stop-after-us", type=int, default=None)
    p.add_argument("--sensor-size", type=int, nargs=2, default=None)
    args = p.parse_args(argv)
    serve_events(args.events, host=args.host, port=args.port, speed=args.speed, packet_us=args.packet_us,
                 stop_after_us=args.stop_after_us, sensor_size=None if args.sensor_size is None
                 else tuple(args.sensor_size), exit_process=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
