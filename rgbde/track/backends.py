"""How the trackers run their networks: eager PyTorch (the reference) or ONNX Runtime (the fast path).

Both take the network inputs as float32 numpy arrays (1, C, S, S) in the
order of the weights' ``input_keys`` and return the normalised delta (6,)
float64 (tanh outputs in [-1, 1]); the predictors denormalise it.

* ``torch``: the module of ``rgbde.learn.weights.load_weights`` in eval mode,
  under ``torch.inference_mode``;
* ``onnx``: the same module exported with the TorchScript exporter (opset 17,
  batch 1, in memory: nothing is written or downloaded), its ELUs rewritten
  into vectorised element-wise ops (``expand_elu``), run by an ONNX Runtime
  ``InferenceSession`` with every graph optimisation (conv + batch-norm
  folding, fused activations), a fixed number of intra-op threads and no
  busy-waiting threads.
  Exports are cached per weights file (path, size, modification time) for
  the process, so the tracker factories of an evaluation export each net once.

Threads: a tracker runs one sample at a time, so intra-op threads beyond the
free cores only fight (measured: a second process with torch's default
threads made tracking ~10x slower). ``threads=None`` takes
``RGBDE_THREADS`` or ``OMP_NUM_THREADS`` when set, else ``min(2, os.cpu_count())``;
give 1 when anything else runs.
"""

from __future__ import annotations

import functools
import io
import os
import warnings
from pathlib import Path

import numpy as np

from rgbde.errors import InputError

BACKENDS = ("torch", "onnx")

#: ONNX Runtime session settings: pool threads spin while a run is in progress
#: (waking sleeping threads for each of the nets' ~100 small ops cost more than
#: the second thread gained) but stop when it returns, so that they do not
#: steal the cores of the other net's session or of the renderer between runs.
SESSION_CONFIG = {"session.intra_op.allow_spinning": "1", "session.force_spinning_stop": "1"}
DEFAULT_BACKEND = "onnx"


def default_threads() -> int:
    """Intra-op threads for one tracker: ``RGBDE_THREADS``, else ``OMP_NUM_THREADS``, else min(2, cores)."""
    for var in ("RGBDE_THREADS", "OMP_NUM_THREADS"):
        env = os.environ.get(var, "").strip()
        if env.isdigit() and int(env) > 0:
            return int(env)
    return max(1, min(2, os.cpu_count() or 1))


class TorchNet:
    """Eager PyTorch: ``net(*arrays) -> (6,)`` float64."""

    backend = "torch"

    def __init__(self, model, *, threads: int | None = None):
        import torch

        torch.set_num_threads(threads or default_threads())
        self.model = model.eval()

    def __call__(self, *inputs: np.ndarray) -> np.ndarray:
        import torch

        xs = [torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)) for x in inputs]
        with torch.inference_mode():
            return self.model(*xs)[0].double().numpy()


def expand_elu(model_bytes: bytes) -> bytes:
    """Rewrite every ``Elu`` node as ``Relu(x) + alpha * (Exp(Min(x, 0)) - 1)`` (the same function).

    ONNX Runtime's CPU ``Elu`` kernel is scalar and took about a quarter of
    both nets' time; the composite runs on its vectorised element-wise kernels
    and measured about 2x faster here, with outputs equal to float rounding.
    """
    import onnx
    from onnx import TensorProto, helper

    model = onnx.load_from_string(model_bytes)
    graph = model.graph
    nodes = []
    consts = {}

    def const(value: float) -> str:
        name = f"rgbde_elu_const_{len(consts)}"
        if value not in consts:
            graph.initializer.append(helper.make_tensor(name, TensorProto.FLOAT, [], [float(value)]))
            consts[value] = name
        return consts[value]

    for i, node in enumerate(graph.node):
        if node.op_type != "Elu" or node.domain not in ("", "ai.onnx"):
            nodes.append(node)
            continue
        alpha = next((a.f for a in node.attribute if a.name == "alpha"), 1.0)
        x, y, p = node.input[0], node.output[0], f"rgbde_elu{i}_"
        nodes += [helper.make_node("Min", [x, const(0.0)], [p + "neg"]),
                  helper.make_node("Exp", [p + "neg"], [p + "exp"]),
                  helper.make_node("Sub", [p + "exp", const(1.0)], [p + "em1"]),
                  helper.make_node("Relu", [x], [p + "pos"])]
        if alpha != 1.0:
            nodes.append(helper.make_node("Mul", [p + "em1", const(alpha)], [p + "em1a"]))
            nodes.append(helper.make_node("Add", [p + "pos", p + "em1a"], [y]))
        else:
            nodes.append(helper.make_node("Add", [p + "pos", p + "em1"], [y]))
    del graph.node[:]
    graph.node.extend(nodes)
    return model.SerializeToString()


@functools.lru_cache(maxsize=8)
def _onnx_bytes(path: str, size: int, mtime_ns: int, test_time: str | None) -> tuple[bytes, tuple[str, ...]]:
    """The ONNX model (bytes) of a weights file, batch 1, and its input names (``test_time``: ``load_net``)."""
    import torch

    from rgbde.learn.weights import example_inputs

    model, meta = _torch_model(path, None, test_time)
    names = tuple(meta["input_keys"])
    inputs = example_inputs(meta, batch=1)
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter is marked deprecated; it needs no onnxscript
        torch.onnx.export(model, inputs, buf, input_names=list(names), output_names=["delta"],
                          opset_version=17, dynamo=False)
    return expand_elu(buf.getvalue()), names


def onnx_model_bytes(weights: str | os.PathLike, test_time: str | None = None) -> tuple[bytes, tuple[str, ...]]:
    """``(onnx bytes, input names)`` for a weights file (exported once per file, mode and process)."""
    p = Path(weights).resolve()
    if not p.is_file():
        raise InputError(p, "no such weights file")
    st = p.stat()
    return _onnx_bytes(str(p), st.st_size, st.st_mtime_ns, test_time)


def _torch_model(weights, kind: str | None, test_time: str | None):
    """``(model, meta)`` wrapped for ``test_time`` (None: the file's own test-time mode)."""
    from rgbde.learn.test_time import TEST_TIME_MODES, with_test_time
    from rgbde.learn.weights import load_weights

    if test_time is None:
        return load_weights(weights, kind=kind)
    if test_time not in TEST_TIME_MODES:
        raise InputError("test_time", f"unknown test-time mode {test_time!r}; expected one of "
                                      f"{', '.join(TEST_TIME_MODES)}")
    model, meta = load_weights(weights, kind=kind, test_time=False)
    return with_test_time(model, test_time), meta


class OnnxNet:
    """ONNX Runtime on the CPU: ``net(*arrays) -> (6,)`` float64."""

    backend = "onnx"

    def __init__(self, weights: str | os.PathLike, *, threads: int | None = None, test_time: str | None = None):
        import onnxruntime as ort

        model_bytes, self.names = onnx_model_bytes(weights, test_time)
        opts = ort.SessionOptions()
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.intra_op_num_threads = int(threads or default_threads())
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        for key, value in SESSION_CONFIG.items():
            opts.add_session_config_entry(key, value)
        self.session = ort.InferenceSession(model_bytes, sess_options=opts, providers=["CPUExecutionProvider"])

    def __call__(self, *inputs: np.ndarray) -> np.ndarray:
        feed = {n: np.ascontiguousarray(x, dtype=np.float32) for n, x in zip(self.names, inputs)}
        return self.session.run(None, feed)[0][0].astype(np.float64)


def load_net(weights: str | os.PathLike, kind: str, *, backend: str = DEFAULT_BACKEND, threads: int | None = None,
             test_time: str | None = None):
    """``(net, meta)`` for a weights file of ``kind`` on ``backend`` (``torch`` or ``onnx``).

    ``test_time``: the view averaging to run (``rgbde.learn.test_time`` modes;
    ``"none"`` is the bare net, one pass); None runs the file's own mode.
    """
    from rgbde.learn.weights import checked_metadata

    if backend not in BACKENDS:
        raise InputError("backend", f"unknown backend {backend!r}; expected one of {', '.join(BACKENDS)}")
    if backend == "torch":
        model, meta = _torch_model(weights, kind, test_time)
        return TorchNet(model, threads=threads), meta
    # The ONNX model is exported once per file and mode (cached); later trackers only read the metadata.
    meta = checked_metadata(weights, kind=kind)
    return OnnxNet(weights, threads=threads, test_time=test_time), meta
