"""Where the network runs when it tracks: devices, precisions and the two backends (PyTorch, ONNX
Runtime) behind one streaming interface (stcmot.runtime)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from stcmot import build_model
from stcmot._hardware import cpu_has_native_bf16
from stcmot.errors import StcmotError
from stcmot.runtime import (
    OnnxModel,
    TorchModel,
    open_model,
    resolve_device,
    resolve_inference_precision,
)

TINY = ["model.backbone={name: tiny}", "model.head_conv=16", "data.input_size=[64,96]"]
NO_CUDA = not torch.cuda.is_available()


def _frames(n=4, shape=(100, 150, 3), seed=0):
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 255, shape, dtype=np.uint8)
    # a moving bright square, so consecutive frames differ where TEBM/TDRM look
    out = []
    for i in range(n):
        f = base.copy()
        f[20 + 5 * i : 40 + 5 * i, 30 + 8 * i : 50 + 8 * i] = 250
        out.append(f)
    return out


def _net(recipe="synthetic", extra=()):
    torch.manual_seed(0)
    net = build_model(recipe, [*TINY, *extra])
    net.recipe = None
    with torch.no_grad():
        # untrained boxes of a few cells, so that every peak has an area, and a heatmap with
        # distinct peaks (an untrained one is flat to 1e-4: TDRM's top-K of frame t-1 would
        # then pick among near-ties, which float rounding orders differently in each backend)
        net.det.wh[-1].bias.fill_(4.0)
        net.det.hm[-1].weight.mul_(30.0)
    return net.eval()


# -- devices and precisions --------------------------------------------------------------------
def test_devices_resolve_or_fail_in_one_line():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device(torch.device("cpu")) == torch.device("cpu")
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto").type == expected and resolve_device(None).type == expected
    for bad, words in (("tpu9", "unknown device"), ("banana", "unknown device")):
        with pytest.raises(StcmotError, match=words) as e:
            resolve_device(bad)
        assert "\n" not in e.value.one_line() and "--device" in str(e.value)
    with pytest.raises(StcmotError, match="unsupported device"):
        resolve_device("meta")


@pytest.mark.skipif(not NO_CUDA, reason="this machine has CUDA")
def test_a_cuda_device_that_is_not_there_is_refused():
    for spec in ("cuda", "cuda:1", "gpu"):
        with pytest.raises(StcmotError, match="use cpu") as e:
            resolve_device(spec)
        assert str(e.value).startswith(f"--device {spec}")


def test_precisions_resolve_like_the_trainers_auto():
    cpu = torch.device("cpu")
    assert resolve_inference_precision("auto", cpu) == ("bf16" if cpu_has_native_bf16() else "32")
    for spelling, value in (("32-true", "32"), ("bf16-mixed", "bf16"), ("16-mixed", "16")):
        assert resolve_inference_precision(spelling, cpu) == value
    with pytest.raises(StcmotError, match="unknown precision"):
        resolve_inference_precision("8", cpu)


def test_torch_model_runs_in_bf16_close_to_fp32():
    """bf16 autocast on the CPU: the heads compute in bf16 (the scores differ from fp32's), the
    weights stay fp32, the decode runs in fp32 (boxes and embeddings are fp32), and the scores
    stay within bf16's accumulated rounding of fp32's (an untrained net: 0.13 +- 0.006 here;
    the tracking difference of a trained model is measured in benchmarks/backends.py)."""
    net32 = TorchModel(_net(), device="cpu", precision="32")
    net16 = TorchModel(_net(), device="cpu", precision="bf16")
    for m in (net32, net16):
        m.configure_decode({"score_threshold": 0.0, "top_k": 20})
    assert net16.precision == "bf16" and "bf16" in net16.describe()
    assert next(net16.net.parameters()).dtype == torch.float32
    for frame in _frames(3):
        a, b = net32.step(frame), net16.step(frame)
        assert len(a) == len(b) == 20 and np.isfinite(b.boxes).all()
        assert b.boxes.dtype == np.float32 and b.embeddings.dtype == np.float32
        assert not np.array_equal(np.sort(a.scores), np.sort(b.scores))  # bf16 did run
        np.testing.assert_allclose(np.sort(b.scores)[-5:], np.sort(a.scores)[-5:], atol=1.5e-2)


def test_open_model_refuses_bad_options_before_any_work(tmp_path):
    with pytest.raises(StcmotError, match="exported ONNX graph runs in fp32"):
        open_model(tmp_path / "m.onnx", precision="bf16")
    with pytest.raises(StcmotError, match="ONNX file not found"):
        open_model(tmp_path / "m.onnx")
    with pytest.raises(StcmotError, match="unknown precision"):
        open_model(tmp_path / "none.ckpt", device="cpu", precision="fp8")


# -- the ONNX Runtime backend ------------------------------------------------------------------
@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    pytest.importorskip("onnxruntime")
    from stcmot.export import export_onnx

    tmp = tmp_path_factory.mktemp("onnx")
    out = {}
    for name, recipe in (("stcmot", "synthetic"), ("fairmot", "synthetic-fairmot")):
        net = _net(recipe)
        net.recipe = {"name": f"tiny-{name}", "tracker": {"name": "sort"}}
        decode = {k: getattr(net, k) for k in net.DECODE_KEYS}  # at export time
        out[name] = (net, export_onnx(net, tmp / f"{name}.onnx"), decode)
    return out


@pytest.mark.parametrize("arm", ["stcmot", "fairmot"])
def test_onnx_steps_equal_the_pytorch_steps(exported, arm):
    """Frame by frame, from a reset, the ONNX graph gives the PyTorch network's detections
    (fp32 rounding only): the first frame is its own previous frame in both, and the state
    (TEBM's and TDRM's frame t-1) is carried between calls. The graph without temporal heads
    has no state inputs (the exporter drops unused inputs) and needs none."""
    from stcmot.export import verify_onnx

    net, path, _ = exported[arm]
    assert verify_onnx(net, path) < 1e-3  # what stcmot export checks, with or without state
    onnx = OnnxModel(path, device="cpu")
    torch_model = TorchModel(net, device="cpu", precision="32")
    for m in (onnx, torch_model):
        m.configure_decode({"score_threshold": 0.0, "top_k": 30})
    assert onnx.input_size == net.input_size == (64, 96)
    assert bool(onnx._state_inputs) == (arm == "stcmot")
    for _ in range(2):  # and again after a reset
        onnx.reset()
        torch_model.reset()
        for frame in _frames(4):
            a, b = torch_model.step(frame), onnx.step(frame)
            assert len(a) == len(b) == 30
            np.testing.assert_allclose(b.scores, a.scores, atol=1e-5)
            np.testing.assert_allclose(b.boxes, a.boxes, atol=1e-3)
            np.testing.assert_allclose(b.embeddings, a.embeddings, atol=1e-4)
            assert (b.classes == a.classes).all()


def test_the_onnx_file_carries_what_tracking_needs(exported):
    import onnx

    net, path, decode = exported["stcmot"]
    meta = json.loads({p.key: p.value for p in onnx.load(str(path)).metadata_props}["stcmot"])
    assert meta["recipe"] == net.recipe and meta["input_size"] == [64, 96]
    assert meta["decode"] == decode and decode["one_per_location"]  # the synthetic recipe's
    assert meta["temporal"] == {"tebm": True, "tdrm": True}
    model = open_model(path, device="cpu")
    assert model.recipe == net.recipe and model.backend == "onnx" and model.precision == "32"
    assert {k: getattr(model._decode, k) for k in model.DECODE_KEYS} == decode


def test_an_onnx_file_is_not_a_checkpoint(exported, tmp_path):
    from stcmot import load_model

    _, path, _ = exported["fairmot"]
    with pytest.raises(StcmotError, match="not a checkpoint: track it with stcmot track --onnx"):
        load_model(path)
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a protobuf")
    with pytest.raises(StcmotError, match="not a readable ONNX model"):
        open_model(junk)


@pytest.mark.skipif(not NO_CUDA, reason="this machine has CUDA")
def test_onnx_on_a_missing_cuda_device_is_refused(exported):
    _, path, _ = exported["fairmot"]
    assert OnnxModel(path).device.type == "cpu"  # auto: the CPU here
    with pytest.raises(StcmotError, match="--device cuda"):
        OnnxModel(path, device="cuda")


@pytest.mark.gpu
@pytest.mark.skipif(NO_CUDA, reason="needs CUDA")
def test_torch_model_on_cuda_matches_the_cpu():
    cpu = TorchModel(_net(), device="cpu", precision="32")
    gpu = TorchModel(_net(), device="cuda", precision="32")
    for m in (cpu, gpu):
        m.configure_decode({"score_threshold": 0.0, "top_k": 20})
    for frame in _frames(3):
        a, b = cpu.step(frame), gpu.step(frame)
        np.testing.assert_allclose(b.scores, a.scores, atol=1e-3)
    half = TorchModel(_net(), device="cuda", precision="auto")
    assert half.precision in ("bf16", "16") and len(half.step(_frames(1)[0])) > 0


def test_a_compiled_backbone_steps_as_eager():
    """``compile=True`` (inductor, weights frozen): the eager network's detections to float
    rounding, frame after frame (the state between frames is the eager heads')."""
    eager = TorchModel(_net(), device="cpu", precision="32")
    compiled = TorchModel(_net(), device="cpu", precision="32", compile=True)
    assert compiled.compiled and "compiled" in compiled.describe()
    for m in (eager, compiled):
        m.configure_decode({"score_threshold": 0.0, "top_k": 20})
    for frame in _frames(3):
        a, b = eager.step(frame), compiled.step(frame)
        np.testing.assert_allclose(b.scores, a.scores, atol=1e-5)
        np.testing.assert_allclose(b.boxes, a.boxes, atol=1e-3)
    with pytest.raises(StcmotError, match="--compile is for a checkpoint"):
        open_model("m.onnx", compile=True)
