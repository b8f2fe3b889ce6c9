"""ONNX Runtime sessions keep the graph they optimised (questmaps.runtime.session): the next start
loads it and skips the optimisation, with the same outputs."""

from __future__ import annotations

import os

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from onnx import TensorProto, helper, numpy_helper

from questmaps import runtime as rt


def _model(path):
    """A small conv net (conv + batch norm + relu, which the optimiser fuses)."""
    rng = np.random.default_rng(0)
    w = numpy_helper.from_array(rng.normal(size=(4, 3, 3, 3)).astype(np.float32), "w")
    b = numpy_helper.from_array(rng.normal(size=4).astype(np.float32), "b")
    scale = numpy_helper.from_array(rng.uniform(0.5, 1.5, 4).astype(np.float32), "scale")
    bias = numpy_helper.from_array(rng.normal(size=4).astype(np.float32), "bias")
    mean = numpy_helper.from_array(rng.normal(size=4).astype(np.float32), "mean")
    var = numpy_helper.from_array(rng.uniform(0.5, 1.5, 4).astype(np.float32), "var")
    nodes = [helper.make_node("Conv", ["x", "w", "b"], ["c"], pads=[1, 1, 1, 1]),
             helper.make_node("BatchNormalization", ["c", "scale", "bias", "mean", "var"], ["n"]),
             helper.make_node("Relu", ["n"], ["y"])]
    graph = helper.make_graph(nodes, "g", [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3, 8, 8])],
                              [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 4, 8, 8])],
                              initializer=[w, b, scale, bias, mean, var])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return path


def _run(sess, x):
    return sess.run(None, {"x": x})[0]


def test_the_optimised_graph_is_kept_and_gives_the_same_outputs(tmp_path):
    path = _model(tmp_path / "net.onnx")
    x = np.random.default_rng(1).normal(size=(1, 3, 8, 8)).astype(np.float32)
    plain = _run(ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]), x)
    opt = rt.optimised_path(path)
    assert not opt.exists()
    first = _run(rt.session(path, threads=1), x)
    assert opt.is_file()
    stamp = opt.stat().st_mtime_ns
    second = _run(rt.session(path, threads=1), x)
    assert opt.stat().st_mtime_ns == stamp  # loaded, not written again
    np.testing.assert_allclose(first, plain, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(second, plain, rtol=1e-5, atol=1e-5)
    assert not [p for p in opt.parent.iterdir() if p.name.endswith(".tmp")]
    assert opt.parent == tmp_path / "optimised"
    # the optimised graph holds fewer nodes than the model (batch norm folded into the conv)
    assert len(onnx.load(str(opt)).graph.node) < 3


def test_an_unreadable_optimised_graph_is_optimised_again(tmp_path, caplog):
    path = _model(tmp_path / "net.onnx")
    opt = rt.optimised_path(path)
    opt.parent.mkdir()
    opt.write_bytes(b"not an onnx file")
    x = np.zeros((1, 3, 8, 8), np.float32)
    out = _run(rt.session(path, threads=1), x)
    assert out.shape == (1, 4, 8, 8)
    assert "optimising" in caplog.text
    onnx.load(str(opt))  # written again, readable


def test_a_cache_it_cannot_write_still_gives_sessions(tmp_path, monkeypatch):
    path = _model(tmp_path / "net.onnx")
    monkeypatch.setattr(rt.os, "access", lambda *a, **k: False)  # a read-only cache folder
    assert _run(rt.session(path, threads=1), np.zeros((1, 3, 8, 8), np.float32)).shape == (1, 4, 8, 8)
    assert not rt.optimised_path(path).exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["net.onnx"]


def test_the_name_follows_the_machine_and_the_file(tmp_path):
    path = _model(tmp_path / "net.onnx")
    opt = rt.optimised_path(path)
    assert opt.parent == tmp_path / "optimised" and opt.name.startswith("net-")
    assert len(rt._machine_key()) == 12
    os.utime(path, ns=(1, 1))  # the same file changed in place: another name
    assert rt.optimised_path(path) != opt


def test_a_missing_file_is_refused_with_its_name(tmp_path):
    with pytest.raises(rt.CheckpointError, match="net.onnx"):
        rt.session(tmp_path / "net.onnx")
    assert not (tmp_path / "optimised").exists()
