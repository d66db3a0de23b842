"""The RPL student and teacher stand-ins (nodes/policy/fixtures/make_rpl.py) against independent
peers:

- an independent numpy forward pass, written from the contract (shared/reference/
  rpl-released-contract.md 1.3 and 3.3) and the models' initializers, agrees with onnxruntime:
  the fixtures are the architecture they claim to be;
- tract and the native engine agree with onnxruntime to 1e-5 in `|ours - ort| / max(1, |ort|)`
  (absolute below 1, relative above), through `rpl-policy-bench`, on seeded random inputs and on
  the contract's input ranges with DFSV's cutoff on either camera;
- the operator forms the native engine plans beyond what the fixtures contain (other
  comparisons, Pow, Slice with negative and strided steps, Expand, Where and Gather with
  broadcasting...) agree with onnxruntime too.
"""

import math
import re
import subprocess
import sys

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from onnx import TensorProto, helper, numpy_helper

from conftest import REPO, bin_dir

MAKE_RPL = REPO / "nodes" / "policy" / "fixtures" / "make_rpl.py"
TOLERANCE = 1e-5


@pytest.fixture(scope="module")
def fixtures(tmp_path_factory):
    out = tmp_path_factory.mktemp("rpl")
    subprocess.run([sys.executable, MAKE_RPL, out], check=True, capture_output=True)
    return {"student": out / "rpl_student_fixture.onnx", "teacher": out / "rpl_teacher_fixture.onnx"}


def ort_run(path, lower, upper):
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    feed = {"actor_obs_lower_body": lower[None].astype(np.float32),
            "actor_obs_upper_body": upper[None].astype(np.float32)}
    return sess.run(["action"], feed)[0][0].astype(np.float64)


# The independent forward pass (float64) ------------------------------------------------------

def weights(path):
    return {t.name: numpy_helper.to_array(t).astype(np.float64) for t in onnx.load(path).graph.initializer}


def conv(x, w, b):
    """Conv2d kernel 4, stride 2, pad 1 of x [C, H, W] with w [O, C, 4, 4]."""
    x = np.pad(x, ((0, 0), (1, 1), (1, 1)))
    c, h, wd = x.shape
    oh, ow = (h - 4) // 2 + 1, (wd - 4) // 2 + 1
    out = np.empty((w.shape[0], oh, ow))
    for i in range(oh):
        for j in range(ow):
            patch = x[:, 2 * i:2 * i + 4, 2 * j:2 * j + 4]
            out[:, i, j] = np.tensordot(w, patch, axes=([1, 2, 3], [0, 1, 2])) + b
    return out


def relu(x):
    return np.maximum(x, 0)


def elu(x):
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))


def mlp(w, prefix, x):
    """Linear-ELU x4, Linear (torch weight layout [out, in])."""
    for i in range(4):
        x = elu(w[f"{prefix}.{2 * i}.weight"] @ x + w[f"{prefix}.{2 * i}.bias"])
    return w[f"{prefix}.8.weight"] @ x + w[f"{prefix}.8.bias"]


def layer_norm(x, g, b):
    m = x.mean(-1, keepdims=True)
    v = ((x - m) ** 2).mean(-1, keepdims=True)
    return (x - m) / np.sqrt(v + 1e-5) * g + b


def gelu(x):
    return 0.5 * x * (1 + np.vectorize(math.erf)(x / math.sqrt(2)))


def dfsv(vx):
    """Contract 1.3: s_front, s_back, each 0 below the 0.1 cutoff."""
    sig = lambda z: 1 / (1 + math.exp(-z))
    s = [1 - sig(4 * (-vx - 0.2)), 1 - sig(4 * (vx - 0.2))]
    return [0.0 if v < 0.1 else v for v in s]


def student_reference(w, lower, upper):
    actor, cmd = lower[:575], lower[5759:5761]
    depth = lower[575:5759].reshape(2, 2, 27, 48)  # [history (older first), camera (front first)]
    feats = []
    for cam, scale in enumerate(dfsv(cmd[0])):
        p = f"actor_lower.vit.cnn.cnns.{cam}"
        x = relu(conv(depth[:, cam], w[p + ".0.weight"], w[p + ".0.bias"]))
        x = relu(conv(x, w[p + ".2.weight"], w[p + ".2.bias"]))
        x = conv(x, w[p + ".4.weight"], w[p + ".4.bias"])  # [32, 3, 6]
        feats.append(x.reshape(32, 18) * scale)
    v = "actor_lower.vit."
    vision = np.concatenate(feats, 1) @ w["onnx::MatMul_" + v + "vision_proj"]
    vision += w[v + "vision_proj.bias"] + w[v + "vision_pos"][0]
    state = actor.reshape(5, 115) @ w["onnx::MatMul_" + v + "state_proj"]
    state += w[v + "state_proj.bias"] + w[v + "state_pos"]
    x = np.concatenate([vision, state])  # 37 tokens, the newest state frame last
    for blk in range(4):
        p = f"{v}blocks.{blk}."
        h = layer_norm(x, w[p + "norm1.weight"], w[p + "norm1.bias"])
        qkv = (h @ w[f"onnx::MatMul_{p}attn.qkv"] + w[p + "attn.qkv.bias"]).reshape(37, 3, 4, 16)
        q, k, val = (qkv[:, i].transpose(1, 0, 2) for i in range(3))  # [heads, 37, 16]
        att = q @ k.transpose(0, 2, 1) / 4.0
        att = np.exp(att - att.max(-1, keepdims=True))
        att /= att.sum(-1, keepdims=True)
        o = (att @ val).transpose(1, 0, 2).reshape(37, 64)
        x = x + o @ w[f"onnx::MatMul_{p}attn.proj"] + w[p + "attn.proj.bias"]
        h = layer_norm(x, w[p + "norm2.weight"], w[p + "norm2.bias"])
        h = gelu(h @ w[f"onnx::MatMul_{p}mlp.fc1"] + w[p + "mlp.fc1.bias"])
        x = x + h @ w[f"onnx::MatMul_{p}mlp.fc2"] + w[p + "mlp.fc2.bias"]
    lower_action = mlp(w, "actor_lower.head", np.concatenate([x[-1], actor]))
    return np.concatenate([lower_action, mlp(w, "actor_upper.module", upper)])


def teacher_reference(w, lower, upper):
    actor, scan = lower[:575], lower[575:735].reshape(1, 16, 10)  # index 10 * ix + iy
    x = relu(conv(scan, w["actor_lower.encoder.0.weight"], w["actor_lower.encoder.0.bias"]))
    x = conv(x, w["actor_lower.encoder.2.weight"], w["actor_lower.encoder.2.bias"]).reshape(-1)
    assert x.shape == (128,)
    lower_action = mlp(w, "actor_lower.module", np.concatenate([x, actor]))
    return np.concatenate([lower_action, mlp(w, "actor_upper.module", upper)])


def contract_inputs(rng, student, vx=0.3):
    actor = rng.uniform(-1, 1, 575)
    perception = rng.uniform(-0.5, 0.5, 5184 if student else 160)
    tail = [vx, rng.uniform(-0.5, 0.5)] if student else []
    return np.concatenate([actor, perception, tail]).astype(np.float32), actor.astype(np.float32)


@pytest.mark.parametrize("vx", [0.3, 1.0, -1.0])
def test_the_student_fixture_is_the_contracts_architecture(fixtures, vx):
    w = weights(fixtures["student"])
    lower, upper = contract_inputs(np.random.default_rng(5), True, vx)
    want = student_reference(w, lower.astype(np.float64), upper.astype(np.float64))
    got = ort_run(fixtures["student"], lower, upper)
    assert got.shape == (29,)
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)


def test_the_teacher_fixture_is_the_contracts_architecture(fixtures):
    w = weights(fixtures["teacher"])
    lower, upper = contract_inputs(np.random.default_rng(6), False)
    want = teacher_reference(w, lower.astype(np.float64), upper.astype(np.float64))
    np.testing.assert_allclose(ort_run(fixtures["teacher"], lower, upper), want, rtol=1e-4, atol=1e-4)


def test_the_fixtures_declare_the_contracts_interface(fixtures):
    for name, lower, opset, policy in [("student", 5761, 14, "dagger_ma"),
                                       ("teacher", 735, 17, "rpl_heightmap_teacher")]:
        m = onnx.load(fixtures[name])
        dims = lambda v: [d.dim_value for d in v.type.tensor_type.shape.dim]
        assert [(i.name, dims(i)) for i in m.graph.input] == [
            ("actor_obs_lower_body", [1, lower]), ("actor_obs_upper_body", [1, 575])]
        assert [(o.name, dims(o)) for o in m.graph.output] == [("action", [1, 29])]
        assert [o.version for o in m.opset_import if o.domain in ("", "ai.onnx")] == [opset]
        assert {p.key: p.value for p in m.metadata_props}["policy"] == f'"{policy}"'


# The engines against onnxruntime, through rpl-policy-bench ------------------------------------

def bench(*args):
    """Runs rpl-policy-bench part 2 on both engines; returns {model file: (tract, native) diff}."""
    exe = bin_dir() / "rpl-policy-bench"
    if not exe.exists():
        pytest.fail(f"{exe} does not exist: build the workspace first (tests/run does)")
    cmd = [exe, "--engine", "both", "--iters", "3", "--warmup", "1", "--tolerance", str(TOLERANCE),
           "--python", sys.executable, *args]
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"rpl-policy-bench failed:\n{proc.stdout}\n{proc.stderr[-4000:]}"
    rows = {}
    for line in proc.stdout.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 11 and re.fullmatch(r"\d\.\de[+-]\d+", cells[-1]):
            rows[cells[0].split("/")[-1]] = (float(cells[-2]), float(cells[-1]))
    return rows, proc.stdout


def test_tract_and_native_agree_with_onnxruntime_on_random_inputs(fixtures):
    rows, out = bench(fixtures["student"], fixtures["teacher"])
    assert set(rows) == {"rpl_student_fixture.onnx", "rpl_teacher_fixture.onnx"}, out
    for model, diffs in rows.items():
        assert max(diffs) <= TOLERANCE, f"{model}: {diffs}\n{out}"


@pytest.mark.parametrize("vx", [1.0, -1.0, 0.0])
def test_tract_and_native_agree_with_onnxruntime_on_contract_inputs(fixtures, tmp_path, vx):
    rng = np.random.default_rng(7)
    for name, student in [("student", True), ("teacher", False)]:
        lower, upper = contract_inputs(rng, student, vx)
        npz = tmp_path / f"{name}.npz"
        np.savez(npz, actor_obs_lower_body=lower[None], actor_obs_upper_body=upper[None])
        rows, out = bench(fixtures[name], "--inputs", npz)
        assert len(rows) == 1 and max(next(iter(rows.values()))) <= TOLERANCE, out


def ops_model():
    """Operator forms the native engine plans beyond the fixtures', on inputs x [2, 3, 4] and
    y [4]."""
    nodes, inits = [], []

    def const(name, value, dtype=np.float32):
        inits.append(numpy_helper.from_array(np.asarray(value, dtype=dtype), name))
        return name

    def node(op, inputs, **attrs):
        out = f"{op}_{len(nodes)}"
        nodes.append(helper.make_node(op, inputs, [out], **attrs))
        return out

    x, y = "x", "y"
    parts = []
    f32 = lambda b: node("Cast", [b], to=TensorProto.FLOAT)  # bool -> float
    parts.append(f32(node("Greater", [x, y])))                               # broadcast compare
    parts.append(f32(node("LessOrEqual", [y, x])))
    parts.append(f32(node("Equal", [node("Abs", [x]), const("half", [[[0.5]]])])))
    parts.append(node("Where", [node("Greater", [x, const("z", 0.0)]), node("Exp", [x]), y]))
    parts.append(node("Pow", [node("Abs", [x]), const("p", 1.5)]))           # powf
    parts.append(node("Pow", [x, y]))                                        # run-time exponent
    parts.append(node("Reciprocal", [node("Add", [node("Abs", [x]), const("one", 1.0)])]))
    parts.append(node("Sqrt", [node("Neg", [node("Neg", [node("Abs", [x])])])]))
    parts.append(node("Erf", [node("Mul", [x, const("two", 2.0)])]))  # unfused (no GELU around)
    parts.append(node("Cast", [node("Cast", [x], to=TensorProto.BOOL)], to=TensorProto.FLOAT))
    rev = node("Slice", [x, const("s0", [-1], np.int64), const("e0", [-100], np.int64),
                         const("a0", [2], np.int64), const("st0", [-1], np.int64)])  # reversed
    parts.append(rev)
    strided = node("Slice", [x, const("s1", [0, 1], np.int64), const("e1", [3, 4], np.int64),
                             const("a1", [1, 2], np.int64), const("st1", [2, 2], np.int64)])  # [2, 2, 2]
    parts.append(node("Concat", [strided, strided], axis=2))
    nodes.append(helper.make_node("Split", [x], ["sa", "sb"], axis=2))
    parts.append(node("Concat", [node("Mul", ["sb", const("three", 3.0)]), "sa"], axis=2))
    parts.append(node("Gather", [x, const("gi", [[2, 0], [1, -1]], np.int64)], axis=2))  # [2, 3, 2, 2]
    parts.append(node("Expand", [y, const("es", [2, 1, 4], np.int64)]))
    shape = node("Concat", [node("Shape", [y]), const("one_i", [1], np.int64)], axis=0)
    parts.append(node("Add", [node("Reshape", [y, shape]), node("ConstantOfShape", [shape],
                               value=numpy_helper.from_array(np.array([0.25], np.float32)))]))
    flat = [node("Reshape", [p, const(f"flat{i}", [-1], np.int64)]) for i, p in enumerate(parts)]
    nodes.append(helper.make_node("Concat", flat, ["out"], axis=0))
    graph = helper.make_graph(
        nodes, "ops_extra",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [2, 3, 4]),
         helper.make_tensor_value_info("y", TensorProto.FLOAT, [4])],
        [helper.make_tensor_value_info("out", TensorProto.FLOAT, [340])], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=8)
    onnx.checker.check_model(model, full_check=True)  # shape inference confirms the 340
    return model


def test_the_native_engines_other_operator_forms_agree_with_onnxruntime(tmp_path):
    path = tmp_path / "ops_extra.onnx"
    onnx.save(ops_model(), path)
    x = np.random.default_rng(8).uniform(-1, 1, (2, 3, 4)).astype(np.float32)
    x[0, 0, :2] = [0.5, -0.5]  # Equal must see exact hits
    npz = tmp_path / "ops.npz"
    np.savez(npz, x=x, y=np.array([0.5, -0.25, 0.0, 2.0], np.float32))
    rows, out = bench(path, "--inputs", npz)
    assert "ops_extra.onnx" in rows and max(rows["ops_extra.onnx"]) <= TOLERANCE, out
