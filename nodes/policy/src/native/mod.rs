//! The native engine: a fixed-shape executor for the ONNX operators that MLP and transformer
//! policies are made of, planned once at load and run with no allocation.
//!
//! At load the graph (parsed by tract-onnx's protobuf reader) becomes a flat list of steps over
//! buffers sized once: reshapes become views of the same buffer, transposes and im2col become
//! gather tables, every product with constant weights becomes one matrix product against
//! weights packed at load, with the following bias add and activation fused in. Convolutions
//! are im2col (a gather table) + that product + a transpose back to NCHW.
//!
//! Supported: Gemm (transA = 0, constant B), MatMul, Conv (2-D, group 1), Add, Sub, Mul, Div,
//! Relu, Elu, Tanh, Sigmoid, Transpose, Concat, Reshape, Flatten, Squeeze, Unsqueeze, Identity,
//! Constant, Softmax, LayerNormalization, ReduceMean. Anything else is refused at load with the
//! operator and node named; such a model runs on tract (`engine: tract`, the default).
//!
//! What it does not do: no dynamic shapes, no integer or f16 tensors at run time, no recurrent
//! operators (the unitree LSTM runs on tract).

mod kernels;

use std::{collections::HashMap, path::Path};

use kernels::Act;
use tract_onnx::{
    pb::{self, tensor_shape_proto::dimension, type_proto},
    prelude::*,
};

use crate::{
    PolicyError,
    engine::{NodeTime, input_shape, model_err},
};

/// A planned model.
pub struct NativeEngine {
    path: String,
    inputs: Vec<(String, Vec<usize>)>,
    input_slots: Vec<usize>,
    outputs: Vec<String>,
    output_slots: Vec<usize>,
    slots: Vec<Vec<f32>>,
    steps: Vec<Step>,
    /// The ONNX node each step comes from (for [`NativeEngine::profile`]).
    step_names: Vec<(String, String)>,
}

#[derive(Debug, Clone, Copy)]
enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
}

impl BinOp {
    #[inline(always)]
    fn apply(self, a: f32, b: f32) -> f32 {
        match self {
            BinOp::Add => a + b,
            BinOp::Sub => a - b,
            BinOp::Mul => a * b,
            BinOp::Div => a / b,
        }
    }
}

/// The ONNX operators the planner handles.
pub const SUPPORTED: &[&str] = &[
    "Constant",
    "Identity",
    "Reshape",
    "Flatten",
    "Squeeze",
    "Unsqueeze",
    "Gemm",
    "MatMul",
    "Conv",
    "Add",
    "Sub",
    "Mul",
    "Div",
    "Relu",
    "Elu",
    "Tanh",
    "Sigmoid",
    "Transpose",
    "Concat",
    "Softmax",
    "LayerNormalization",
    "ReduceMean",
];

/// `u32::MAX` in a gather table reads as 0 (convolution padding).
const ZERO: u32 = u32::MAX;

enum Step {
    /// `out[m x n] = a[m x k] * w (+ bias)`, then `act`.
    Gemm {
        a: usize,
        m: usize,
        k: usize,
        n: usize,
        w: Vec<f32>,
        bias: Option<Vec<f32>>,
        act: Option<Act>,
        out: usize,
    },
    /// An unpadded convolution as a product with its patches read in place:
    /// `out[q x n] = patch(q) * w (+ bias)`, then `act` (`q` = batch x output positions).
    Conv {
        x: usize,
        bases: Vec<u32>,
        offsets: Vec<u32>,
        w: Vec<f32>,
        n: usize,
        bias: Option<Vec<f32>>,
        act: Option<Act>,
        out: usize,
    },
    /// Per batch, `[rows x cols]` to `[cols x rows]`.
    Transpose2 {
        x: usize,
        rows: usize,
        cols: usize,
        out: usize,
    },
    /// `out[i] = x[table[i]]`.
    Gather {
        x: usize,
        table: Vec<u32>,
        out: usize,
    },
    /// Batched product of two run-time tensors; a stride of 0 broadcasts that side.
    BatchMatMul {
        a: usize,
        b: usize,
        batch: usize,
        m: usize,
        k: usize,
        n: usize,
        a_stride: usize,
        b_stride: usize,
        out: usize,
    },
    /// Elementwise with broadcasting through index tables (`None`: same index as the output).
    Binary {
        op: BinOp,
        a: usize,
        b: usize,
        a_idx: Option<Vec<u32>>,
        b_idx: Option<Vec<u32>>,
        out: usize,
    },
    Unary {
        act: Act,
        x: usize,
        out: usize,
    },
    /// `outer` repetitions of each part's `block` values, parts in order.
    Concat {
        parts: Vec<(usize, usize)>,
        outer: usize,
        out: usize,
    },
    LayerNorm {
        x: usize,
        g: Vec<f32>,
        b: Vec<f32>,
        eps: f32,
        out: usize,
    },
    Softmax {
        x: usize,
        len: usize,
        inner: usize,
        out: usize,
    },
    /// `out[table[i]] += x[i]`, then times `scale`.
    Reduce {
        x: usize,
        table: Vec<u32>,
        scale: f32,
        out: usize,
    },
}

impl Step {
    fn out(&self) -> usize {
        match self {
            Step::Gemm { out, .. }
            | Step::Conv { out, .. }
            | Step::Transpose2 { out, .. }
            | Step::Gather { out, .. }
            | Step::BatchMatMul { out, .. }
            | Step::Binary { out, .. }
            | Step::Unary { out, .. }
            | Step::Concat { out, .. }
            | Step::LayerNorm { out, .. }
            | Step::Softmax { out, .. }
            | Step::Reduce { out, .. } => *out,
        }
    }

    fn kind(&self) -> &'static str {
        match self {
            Step::Gemm { act: None, .. } => "Gemm",
            Step::Gemm { act: Some(_), .. } => "Gemm+act",
            Step::Conv { act: None, .. } => "Conv",
            Step::Conv { act: Some(_), .. } => "Conv+act",
            Step::Transpose2 { .. } => "Transpose",
            Step::Gather { .. } => "Gather",
            Step::BatchMatMul { .. } => "BatchMatMul",
            Step::Binary { .. } => "Binary",
            Step::Unary { .. } => "Unary",
            Step::Concat { .. } => "Concat",
            Step::LayerNorm { .. } => "LayerNorm",
            Step::Softmax { .. } => "Softmax",
            Step::Reduce { .. } => "Reduce",
        }
    }

    /// Runs the step; `out` is its output buffer, taken out of `slots` for the call.
    fn run(&self, slots: &[Vec<f32>], out: &mut [f32]) {
        match self {
            Step::Gemm { a, m, k, n, w, bias, act, .. } => {
                kernels::gemm(&slots[*a], *m, *k, w, *n, bias.as_deref(), out);
                if let Some(act) = act {
                    act.apply(out);
                }
            }
            Step::Conv { x, bases, offsets, w, n, bias, act, .. } => {
                kernels::conv_gemm(&slots[*x], bases, offsets, w, *n, bias.as_deref(), out);
                if let Some(act) = act {
                    act.apply(out);
                }
            }
            Step::Transpose2 { x, rows, cols, .. } => {
                let x = &slots[*x];
                let block = rows * cols;
                for (xb, ob) in x.chunks_exact(block).zip(out.chunks_exact_mut(block)) {
                    for c in 0..*cols {
                        for (r, o) in ob[c * rows..(c + 1) * rows].iter_mut().enumerate() {
                            *o = xb[r * cols + c];
                        }
                    }
                }
            }
            Step::Gather { x, table, .. } => {
                let x = &slots[*x];
                for (o, &i) in out.iter_mut().zip(table) {
                    *o = if i == ZERO { 0.0 } else { x[i as usize] };
                }
            }
            Step::BatchMatMul { a, b, batch, m, k, n, a_stride, b_stride, .. } => {
                let (a, b) = (&slots[*a], &slots[*b]);
                for t in 0..*batch {
                    let (a, b) = (&a[t * a_stride..], &b[t * b_stride..]);
                    let c = &mut out[t * m * n..(t + 1) * m * n];
                    c.fill(0.0);
                    for i in 0..*m {
                        for p in 0..*k {
                            let x = a[i * k + p];
                            for j in 0..*n {
                                c[i * n + j] += x * b[p * n + j];
                            }
                        }
                    }
                }
            }
            Step::Binary { op, a, b, a_idx, b_idx, .. } => {
                let (a, b) = (&slots[*a], &slots[*b]);
                match (a_idx, b_idx) {
                    (None, None) => {
                        for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
                            *o = op.apply(*x, *y);
                        }
                    }
                    _ => {
                        for (i, o) in out.iter_mut().enumerate() {
                            let ia = a_idx.as_ref().map_or(i, |t| t[i] as usize);
                            let ib = b_idx.as_ref().map_or(i, |t| t[i] as usize);
                            *o = op.apply(a[ia], b[ib]);
                        }
                    }
                }
            }
            Step::Unary { act, x, .. } => {
                out.copy_from_slice(&slots[*x]);
                act.apply(out);
            }
            Step::Concat { parts, outer, .. } => {
                let mut at = 0;
                for o in 0..*outer {
                    for (slot, block) in parts {
                        out[at..at + block]
                            .copy_from_slice(&slots[*slot][o * block..(o + 1) * block]);
                        at += block;
                    }
                }
            }
            Step::LayerNorm { x, g, b, eps, .. } => {
                kernels::layer_norm(&slots[*x], g, b, *eps, out)
            }
            Step::Softmax { x, len, inner, .. } => kernels::softmax(&slots[*x], *len, *inner, out),
            Step::Reduce { x, table, scale, .. } => {
                out.fill(0.0);
                for (v, &t) in slots[*x].iter().zip(table) {
                    out[t as usize] += v;
                }
                out.iter_mut().for_each(|v| *v *= scale);
            }
        }
    }
}

/// A value of the graph while planning.
#[derive(Clone)]
enum Val {
    /// A run-time buffer.
    Slot { slot: usize, shape: Vec<usize> },
    /// A constant f32 tensor (materialized into a buffer only when a step reads it).
    Const { data: Vec<f32>, shape: Vec<usize> },
    /// A constant integer tensor (shapes, axes).
    Ints { data: Vec<i64>, shape: Vec<usize> },
}

impl Val {
    fn shape(&self) -> &[usize] {
        match self {
            Val::Slot { shape, .. } | Val::Const { shape, .. } | Val::Ints { shape, .. } => shape,
        }
    }
}

struct Planner<'a> {
    path: &'a str,
    opset: i64,
    model_dir: Option<String>,
    vals: HashMap<String, Val>,
    slots: Vec<Vec<f32>>,
    steps: Vec<Step>,
    step_names: Vec<(String, String)>,
    /// How many node inputs and graph outputs read each value.
    uses: HashMap<String, usize>,
    /// For views (reshapes), the value that owns the buffer.
    root: HashMap<String, String>,
    /// Values whose every element is a fixed permutation of a fusable Gemm's output: the step.
    gemm_of: HashMap<String, usize>,
    /// Values that are exactly a Gemm's output buffer (bias fusion needs the layout).
    gemm_direct: HashMap<String, usize>,
}

/// A node's name, else its first output's.
fn node_label(node: &pb::NodeProto) -> String {
    if node.name.is_empty() {
        node.output.first().cloned().unwrap_or_default()
    } else {
        node.name.clone()
    }
}

fn err(path: &str, node: &pb::NodeProto, msg: impl std::fmt::Display) -> PolicyError {
    PolicyError::Model(format!("{path}: node `{}` ({}): {msg}", node_label(node), node.op_type))
}

fn attr<'n>(node: &'n pb::NodeProto, name: &str) -> Option<&'n pb::AttributeProto> {
    node.attribute.iter().find(|a| a.name == name)
}

fn attr_i(node: &pb::NodeProto, name: &str, default: i64) -> i64 {
    attr(node, name).map_or(default, |a| a.i)
}

fn attr_f(node: &pb::NodeProto, name: &str, default: f32) -> f32 {
    attr(node, name).map_or(default, |a| a.f)
}

fn attr_ints(node: &pb::NodeProto, name: &str) -> Option<Vec<i64>> {
    attr(node, name).map(|a| a.ints.clone())
}

/// Row-major strides of `shape`.
fn strides(shape: &[usize]) -> Vec<usize> {
    let mut s = vec![1; shape.len()];
    for i in (0..shape.len().saturating_sub(1)).rev() {
        s[i] = s[i + 1] * shape[i + 1];
    }
    s
}

/// For each element of `out_shape`, the index of the element of `in_shape` it reads under
/// numpy broadcasting (`in_shape` right-aligned).
fn broadcast_table(in_shape: &[usize], out_shape: &[usize]) -> Vec<u32> {
    let off = out_shape.len() - in_shape.len();
    let in_strides = strides(in_shape);
    let out_strides = strides(out_shape);
    let total: usize = out_shape.iter().product();
    (0..total)
        .map(|i| {
            let mut src = 0;
            for (d, &n) in in_shape.iter().enumerate() {
                let coord = i / out_strides[d + off] % out_shape[d + off];
                if n != 1 {
                    src += coord * in_strides[d];
                }
            }
            src as u32
        })
        .collect()
}

/// `out[i] = in[table[i]]` for `in` of `shape` transposed by `perm`.
fn transpose_table(shape: &[usize], perm: &[usize]) -> Vec<u32> {
    let out_shape: Vec<usize> = perm.iter().map(|&p| shape[p]).collect();
    let in_strides = strides(shape);
    let out_strides = strides(&out_shape);
    let total: usize = shape.iter().product();
    (0..total)
        .map(|i| {
            let mut src = 0;
            for (d, &p) in perm.iter().enumerate() {
                src += (i / out_strides[d] % out_shape[d]) * in_strides[p];
            }
            src as u32
        })
        .collect()
}

fn axis_of(axis: i64, rank: usize) -> Option<usize> {
    let a = if axis < 0 { axis + rank as i64 } else { axis };
    (0..rank as i64).contains(&a).then_some(a as usize)
}

impl<'a> Planner<'a> {
    fn new_slot(&mut self, len: usize) -> usize {
        self.slots.push(vec![0.0; len]);
        self.slots.len() - 1
    }

    fn val(&self, node: &pb::NodeProto, i: usize) -> Result<&Val, PolicyError> {
        let name = node
            .input
            .get(i)
            .filter(|n| !n.is_empty())
            .ok_or_else(|| err(self.path, node, format!("input {i} missing")))?;
        self.vals.get(name).ok_or_else(|| err(self.path, node, format!("unknown value `{name}`")))
    }

    fn opt_val(&self, node: &pb::NodeProto, i: usize) -> Option<&Val> {
        node.input.get(i).filter(|n| !n.is_empty()).and_then(|n| self.vals.get(n))
    }

    /// The buffer of input `i`, materializing a constant.
    fn slot(&mut self, node: &pb::NodeProto, i: usize) -> Result<(usize, Vec<usize>), PolicyError> {
        match self.val(node, i)?.clone() {
            Val::Slot { slot, shape } => Ok((slot, shape)),
            Val::Const { data, shape } => {
                let s = self.new_slot(0);
                self.slots[s] = data;
                self.vals
                    .insert(node.input[i].clone(), Val::Slot { slot: s, shape: shape.clone() });
                Ok((s, shape))
            }
            Val::Ints { .. } => {
                Err(err(self.path, node, format!("input {i} is an integer tensor")))
            }
        }
    }

    fn consts(
        &self,
        node: &pb::NodeProto,
        i: usize,
    ) -> Result<(Vec<f32>, Vec<usize>), PolicyError> {
        match self.val(node, i)? {
            Val::Const { data, shape } => Ok((data.clone(), shape.clone())),
            Val::Ints { data, shape } => {
                Ok((data.iter().map(|&v| v as f32).collect(), shape.clone()))
            }
            Val::Slot { .. } => Err(err(self.path, node, format!("input {i} must be a constant"))),
        }
    }

    fn ints(&self, node: &pb::NodeProto, i: usize) -> Result<Vec<i64>, PolicyError> {
        match self.val(node, i)? {
            Val::Ints { data, .. } => Ok(data.clone()),
            _ => Err(err(self.path, node, format!("input {i} must be a constant integer tensor"))),
        }
    }

    fn push(&mut self, node: &pb::NodeProto, step: Step, shape: Vec<usize>) -> usize {
        let out = step.out();
        self.steps.push(step);
        self.step_names.push((node_label(node), node.op_type.clone()));
        self.vals.insert(node.output[0].clone(), Val::Slot { slot: out, shape });
        self.steps.len() - 1
    }

    /// The value whose buffer `name` is a view of (itself if none).
    fn root_of(&self, name: &str) -> String {
        self.root.get(name).cloned().unwrap_or_else(|| name.to_string())
    }

    /// A buffer read once (through any of its views), by the node being planned: graph outputs
    /// count as readers.
    fn single_use(&self, name: &str) -> bool {
        self.uses.get(&self.root_of(name)) == Some(&1)
    }

    fn load_tensor(&self, t: &pb::TensorProto) -> Result<Val, PolicyError> {
        let e = |m: String| PolicyError::Model(format!("{}: tensor `{}`: {m}", self.path, t.name));
        // FLOAT, INT32, INT64, DOUBLE, FLOAT16
        if ![1, 6, 7, 11, 10].contains(&t.data_type) {
            return Err(e(format!("data type {} is not supported", t.data_type)));
        }
        let resolver = tract_onnx::data_resolver::default();
        let tensor = tract_onnx::tensor::load_tensor(&*resolver, t, self.model_dir.as_deref())
            .map_err(|x| e(x.to_string()))?;
        let shape = tensor.shape().to_vec();
        fn values<T: Datum + Copy>(t: &Tensor) -> TractResult<Vec<T>> {
            t.cast_to::<T>()?.try_as_plain_ram()?.as_slice::<T>().map(<[T]>::to_vec)
        }
        if t.data_type == 6 || t.data_type == 7 {
            Ok(Val::Ints { data: values(&tensor).map_err(|x| e(x.to_string()))?, shape })
        } else {
            Ok(Val::Const { data: values(&tensor).map_err(|x| e(x.to_string()))?, shape })
        }
    }

    fn plan(&mut self, node: &pb::NodeProto) -> Result<(), PolicyError> {
        let p = self.path;
        if !node.domain.is_empty() && node.domain != "ai.onnx" {
            return Err(err(p, node, format!("domain `{}` is not supported", node.domain)));
        }
        if !SUPPORTED.contains(&node.op_type.as_str()) {
            return Err(err(
                p,
                node,
                format!(
                    "operator `{}` is not supported by the native engine (use engine: tract)",
                    node.op_type
                ),
            ));
        }
        let out_name = node.output.first().cloned().unwrap_or_default();
        let used_outputs =
            node.output.iter().skip(1).filter(|o| self.uses.contains_key(*o)).count();
        if used_outputs > 0 {
            return Err(err(p, node, "only the first output is supported"));
        }
        match node.op_type.as_str() {
            "Constant" => {
                let t = attr(node, "value")
                    .and_then(|a| a.t.as_ref())
                    .ok_or_else(|| err(p, node, "only `value` constants are supported"))?;
                let v = self.load_tensor(t)?;
                self.vals.insert(out_name, v);
            }
            "Identity" | "Reshape" | "Flatten" | "Squeeze" | "Unsqueeze" => {
                let v = self.val(node, 0)?.clone();
                let shape = v.shape().to_vec();
                let total: usize = shape.iter().product();
                let new_shape = match node.op_type.as_str() {
                    "Identity" => shape.clone(),
                    "Reshape" => {
                        let want = self.ints(node, 1)?;
                        let allow_zero = attr_i(node, "allowzero", 0) != 0;
                        let mut s: Vec<usize> = Vec::new();
                        let mut infer = None;
                        for (d, &w) in want.iter().enumerate() {
                            match w {
                                -1 => {
                                    infer = Some(d);
                                    s.push(1)
                                }
                                0 if !allow_zero => s.push(*shape.get(d).ok_or_else(|| {
                                    err(p, node, "0 in the shape past the input's rank")
                                })?),
                                w if w >= 0 => s.push(w as usize),
                                _ => return Err(err(p, node, format!("bad shape {want:?}"))),
                            }
                        }
                        if let Some(d) = infer {
                            let rest: usize = s.iter().product();
                            s[d] = total.checked_div(rest).unwrap_or(0);
                        }
                        s
                    }
                    "Flatten" => {
                        let axis = axis_of(attr_i(node, "axis", 1), shape.len() + 1)
                            .ok_or_else(|| err(p, node, "bad axis"))?;
                        vec![shape[..axis].iter().product(), shape[axis..].iter().product()]
                    }
                    "Squeeze" => {
                        let axes = match attr_ints(node, "axes") {
                            Some(a) => Some(a),
                            None if node.input.len() > 1 => Some(self.ints(node, 1)?),
                            None => None,
                        };
                        let axes: Vec<usize> = match axes {
                            Some(a) => a.iter().filter_map(|&x| axis_of(x, shape.len())).collect(),
                            None => (0..shape.len()).filter(|&d| shape[d] == 1).collect(),
                        };
                        (0..shape.len()).filter(|d| !axes.contains(d)).map(|d| shape[d]).collect()
                    }
                    _ => {
                        let axes = match attr_ints(node, "axes") {
                            Some(a) => a,
                            None => self.ints(node, 1)?,
                        };
                        let rank = shape.len() + axes.len();
                        let axes: Vec<usize> =
                            axes.iter().filter_map(|&x| axis_of(x, rank)).collect();
                        let mut it = shape.iter();
                        (0..rank)
                            .map(|d| {
                                if axes.contains(&d) { 1 } else { it.next().copied().unwrap_or(1) }
                            })
                            .collect()
                    }
                };
                if new_shape.iter().product::<usize>() != total {
                    return Err(err(p, node, format!("cannot reshape {shape:?} to {new_shape:?}")));
                }
                let nv = match v {
                    Val::Slot { slot, .. } => Val::Slot { slot, shape: new_shape },
                    Val::Const { data, .. } => Val::Const { data, shape: new_shape },
                    Val::Ints { data, .. } => Val::Ints { data, shape: new_shape },
                };
                let src = &node.input[0];
                if let Some(&g) = self.gemm_of.get(src) {
                    self.gemm_of.insert(out_name.clone(), g);
                }
                if let Some(&g) = self.gemm_direct.get(src) {
                    self.gemm_direct.insert(out_name.clone(), g);
                }
                // A view shares its source's buffer: its readers count as readers of the root.
                let root = self.root_of(src);
                let u = self.uses.get(&out_name).copied().unwrap_or(0);
                let r = self.uses.entry(root.clone()).or_default();
                *r = (*r + u).saturating_sub(1);
                self.root.insert(out_name.clone(), root);
                self.vals.insert(out_name, nv);
            }
            "Gemm" => {
                if attr_i(node, "transA", 0) != 0 {
                    return Err(err(p, node, "transA = 1 is not supported"));
                }
                let (a, ashape) = self.slot(node, 0)?;
                let (b, bshape) = self.consts(node, 1)?;
                if ashape.len() != 2 || bshape.len() != 2 {
                    return Err(err(p, node, "inputs must be 2-D"));
                }
                let trans_b = attr_i(node, "transB", 0) != 0;
                let (k, n) = if trans_b { (bshape[1], bshape[0]) } else { (bshape[0], bshape[1]) };
                if ashape[1] != k {
                    return Err(err(p, node, format!("A {ashape:?} does not fit B {bshape:?}")));
                }
                let b = if trans_b { transpose2(&b, n, k) } else { b };
                let w = kernels::pack_b(&b, k, n, attr_f(node, "alpha", 1.0));
                let m = ashape[0];
                let bias = match self.opt_val(node, 2) {
                    None => None,
                    Some(_) => {
                        let (c, cshape) = self.consts(node, 2)?;
                        let beta = attr_f(node, "beta", 1.0);
                        Some(self.row_bias(node, &c, &cshape, n, beta)?)
                    }
                };
                let out = self.new_slot(m * n);
                let s = Step::Gemm { a, m, k, n, w, bias, act: None, out };
                let ix = self.push(node, s, vec![m, n]);
                self.gemm_of.insert(out_name.clone(), ix);
                self.gemm_direct.insert(out_name, ix);
            }
            "MatMul" => {
                let ashape = self.val(node, 0)?.shape().to_vec();
                let bv = self.val(node, 1)?.clone();
                let bshape = bv.shape().to_vec();
                if ashape.len() < 2 || bshape.len() < 2 {
                    return Err(err(p, node, "1-D operands are not supported"));
                }
                let (m, k) = (ashape[ashape.len() - 2], ashape[ashape.len() - 1]);
                let n = bshape[bshape.len() - 1];
                if bshape[bshape.len() - 2] != k {
                    return Err(err(p, node, format!("{ashape:?} x {bshape:?}")));
                }
                let abatch: usize = ashape[..ashape.len() - 2].iter().product();
                let bbatch: usize = bshape[..bshape.len() - 2].iter().product();
                let mut out_shape = if ashape.len() >= bshape.len() {
                    ashape[..ashape.len() - 2].to_vec()
                } else {
                    bshape[..bshape.len() - 2].to_vec()
                };
                out_shape.extend([m, n]);
                let (a, _) = self.slot(node, 0)?;
                if let (Val::Const { data, .. }, 1) = (&bv, bbatch) {
                    let w = kernels::pack_b(data, k, n, 1.0);
                    let rows = abatch * m;
                    let out = self.new_slot(rows * n);
                    let s = Step::Gemm { a, m: rows, k, n, w, bias: None, act: None, out };
                    let ix = self.push(node, s, out_shape);
                    self.gemm_of.insert(out_name.clone(), ix);
                    self.gemm_direct.insert(out_name, ix);
                } else {
                    if abatch != bbatch && abatch != 1 && bbatch != 1 {
                        return Err(err(p, node, format!("batch {ashape:?} x {bshape:?}")));
                    }
                    let (b, _) = self.slot(node, 1)?;
                    let batch = abatch.max(bbatch);
                    let a_stride = if abatch == 1 { 0 } else { m * k };
                    let b_stride = if bbatch == 1 { 0 } else { k * n };
                    let out = self.new_slot(batch * m * n);
                    let s = Step::BatchMatMul { a, b, batch, m, k, n, a_stride, b_stride, out };
                    self.push(node, s, out_shape);
                }
            }
            "Conv" => self.conv(node)?,
            "Add" | "Sub" | "Mul" | "Div" => {
                if node.op_type == "Add" && self.fuse_bias(node)? {
                    return Ok(());
                }
                let op = match node.op_type.as_str() {
                    "Add" => BinOp::Add,
                    "Sub" => BinOp::Sub,
                    "Mul" => BinOp::Mul,
                    _ => BinOp::Div,
                };
                let (a, ashape) = self.slot(node, 0)?;
                let (b, bshape) = self.slot(node, 1)?;
                let shape = broadcast(&ashape, &bshape).ok_or_else(|| {
                    err(p, node, format!("cannot broadcast {ashape:?} and {bshape:?}"))
                })?;
                let a_idx = (ashape != shape).then(|| broadcast_table(&ashape, &shape));
                let b_idx = (bshape != shape).then(|| broadcast_table(&bshape, &shape));
                let out = self.new_slot(shape.iter().product());
                self.push(node, Step::Binary { op, a, b, a_idx, b_idx, out }, shape);
            }
            "Relu" | "Elu" | "Tanh" | "Sigmoid" => {
                let act = match node.op_type.as_str() {
                    "Relu" => Act::Relu,
                    "Elu" => Act::Elu(attr_f(node, "alpha", 1.0)),
                    "Tanh" => Act::Tanh,
                    _ => Act::Sigmoid,
                };
                let src = node.input.first().cloned().unwrap_or_default();
                if let Some(&g) = self.gemm_of.get(&src)
                    && self.single_use(&src)
                    && let Step::Gemm { act: slot_act @ None, .. }
                    | Step::Conv { act: slot_act @ None, .. } = &mut self.steps[g]
                {
                    *slot_act = Some(act);
                    let v = self.val(node, 0)?.clone();
                    self.vals.insert(out_name, v);
                    return Ok(());
                }
                let (x, shape) = self.slot(node, 0)?;
                let out = self.new_slot(shape.iter().product());
                self.push(node, Step::Unary { act, x, out }, shape);
            }
            "Transpose" => {
                let v = self.val(node, 0)?.clone();
                let shape = v.shape().to_vec();
                let perm: Vec<usize> = match attr_ints(node, "perm") {
                    Some(pm) => pm.iter().map(|&x| x as usize).collect(),
                    None => (0..shape.len()).rev().collect(),
                };
                let mut sorted = perm.clone();
                sorted.sort_unstable();
                if sorted != (0..shape.len()).collect::<Vec<_>>() {
                    return Err(err(p, node, format!("bad perm {perm:?}")));
                }
                let out_shape: Vec<usize> = perm.iter().map(|&d| shape[d]).collect();
                let table = transpose_table(&shape, &perm);
                if let Val::Const { data, .. } = &v {
                    let data = table.iter().map(|&i| data[i as usize]).collect();
                    self.vals.insert(out_name, Val::Const { data, shape: out_shape });
                    return Ok(());
                }
                let (x, _) = self.slot(node, 0)?;
                let out = self.new_slot(table.len());
                self.push(node, Step::Gather { x, table, out }, out_shape);
            }
            "Concat" => {
                let first = self.val(node, 0)?.shape().to_vec();
                let axis = axis_of(attr_i(node, "axis", 0), first.len())
                    .ok_or_else(|| err(p, node, "bad axis"))?;
                let mut parts = Vec::new();
                let mut out_shape = first.clone();
                out_shape[axis] = 0;
                for i in 0..node.input.len() {
                    let (s, shape) = self.slot(node, i)?;
                    if shape.len() != first.len()
                        || (0..shape.len()).any(|d| d != axis && shape[d] != first[d])
                    {
                        return Err(err(p, node, format!("{shape:?} does not fit {first:?}")));
                    }
                    out_shape[axis] += shape[axis];
                    parts.push((s, shape[axis..].iter().product()));
                }
                let outer = first[..axis].iter().product();
                let out = self.new_slot(out_shape.iter().product());
                self.push(node, Step::Concat { parts, outer, out }, out_shape);
            }
            "Softmax" => {
                let (x, shape) = self.slot(node, 0)?;
                let default = if self.opset >= 13 { -1 } else { 1 };
                let axis = axis_of(attr_i(node, "axis", default), shape.len())
                    .ok_or_else(|| err(p, node, "bad axis"))?;
                let (len, inner) = if self.opset >= 13 {
                    (shape[axis], shape[axis + 1..].iter().product())
                } else {
                    (shape[axis..].iter().product(), 1)
                };
                let out = self.new_slot(shape.iter().product());
                self.push(node, Step::Softmax { x, len, inner, out }, shape);
            }
            "LayerNormalization" => {
                let (x, shape) = self.slot(node, 0)?;
                let axis = axis_of(attr_i(node, "axis", -1), shape.len())
                    .ok_or_else(|| err(p, node, "bad axis"))?;
                let d: usize = shape[axis..].iter().product();
                let (g, _) = self.consts(node, 1)?;
                let b = match self.opt_val(node, 2) {
                    Some(_) => self.consts(node, 2)?.0,
                    None => vec![0.0; d],
                };
                if g.len() != d || b.len() != d {
                    return Err(err(p, node, format!("scale/bias must have {d} values")));
                }
                let eps = attr_f(node, "epsilon", 1e-5);
                let out = self.new_slot(shape.iter().product());
                self.push(node, Step::LayerNorm { x, g, b, eps, out }, shape);
            }
            "ReduceMean" => {
                let (x, shape) = self.slot(node, 0)?;
                let axes = match attr_ints(node, "axes") {
                    Some(a) => Some(a),
                    None if node.input.len() > 1 && !node.input[1].is_empty() => {
                        Some(self.ints(node, 1)?)
                    }
                    None => None,
                };
                let axes: Vec<usize> = match axes {
                    Some(a) if !a.is_empty() => a
                        .iter()
                        .map(|&v| axis_of(v, shape.len()).ok_or_else(|| err(p, node, "bad axis")))
                        .collect::<Result<_, _>>()?,
                    _ if attr_i(node, "noop_with_empty_axes", 0) != 0 => Vec::new(),
                    _ => (0..shape.len()).collect(),
                };
                let keep = attr_i(node, "keepdims", 1) != 0;
                let kept: Vec<usize> = (0..shape.len())
                    .map(|d| if axes.contains(&d) { 1 } else { shape[d] })
                    .collect();
                // Each input element's output index: `kept` broadcast over the input shape.
                let table = broadcast_table(&kept, &shape);
                let count: usize = axes.iter().map(|&d| shape[d]).product();
                let out_shape = if keep {
                    kept.clone()
                } else {
                    (0..shape.len()).filter(|d| !axes.contains(d)).map(|d| shape[d]).collect()
                };
                let out = self.new_slot(kept.iter().product());
                let s = Step::Reduce { x, table, scale: 1.0 / count.max(1) as f32, out };
                self.push(node, s, out_shape);
            }
            other => return Err(err(p, node, format!("operator `{other}` is not planned"))),
        }
        Ok(())
    }

    /// A bias of `n` values from a Gemm `C` of `cshape` (broadcast along rows), times `beta`.
    fn row_bias(
        &self,
        node: &pb::NodeProto,
        c: &[f32],
        cshape: &[usize],
        n: usize,
        beta: f32,
    ) -> Result<Vec<f32>, PolicyError> {
        let total: usize = cshape.iter().product();
        let last = cshape.last().copied().unwrap_or(1);
        if total == n && last == n {
            Ok(c.iter().map(|v| v * beta).collect())
        } else if total == 1 {
            Ok(vec![c[0] * beta; n])
        } else {
            Err(err(self.path, node, format!("bias of shape {cshape:?} is not a row of {n}")))
        }
    }

    /// `Add(gemm, const row)` folded into the Gemm's bias; true when done.
    fn fuse_bias(&mut self, node: &pb::NodeProto) -> Result<bool, PolicyError> {
        for (gi, ci) in [(0, 1), (1, 0)] {
            let Some(src) = node.input.get(gi).cloned() else { continue };
            let Some(&g) = self.gemm_direct.get(&src) else { continue };
            if !self.single_use(&src) {
                continue;
            }
            let Some(Val::Const { data, shape }) = self.opt_val(node, ci).cloned() else {
                continue;
            };
            let src_shape = self.val(node, gi)?.shape().to_vec();
            let Step::Gemm { n, act: None, bias, .. } = &mut self.steps[g] else { continue };
            let n = *n;
            // Only a row broadcast that leaves the output shape unchanged.
            if data.len() != n
                || shape.last() != Some(&n)
                || shape.len() > src_shape.len()
                || src_shape.last() != Some(&n)
            {
                continue;
            }
            match bias {
                Some(b) => b.iter_mut().zip(&data).for_each(|(b, d)| *b += d),
                None => *bias = Some(data),
            }
            let v = self.val(node, gi)?.clone();
            let out_name = node.output[0].clone();
            self.gemm_of.insert(out_name.clone(), g);
            self.gemm_direct.insert(out_name.clone(), g);
            self.vals.insert(out_name, v);
            return Ok(true);
        }
        Ok(false)
    }

    fn conv(&mut self, node: &pb::NodeProto) -> Result<(), PolicyError> {
        let p = self.path;
        let (x, xs) = self.slot(node, 0)?;
        let (w, ws) = self.consts(node, 1)?;
        if xs.len() != 4 || ws.len() != 4 {
            return Err(err(p, node, "only 2-D convolutions are supported"));
        }
        if attr_i(node, "group", 1) != 1 {
            return Err(err(p, node, "group != 1 is not supported"));
        }
        if let Some(a) = attr(node, "auto_pad")
            && !a.s.is_empty()
            && a.s != b"NOTSET"
        {
            return Err(err(p, node, "auto_pad is not supported"));
        }
        let (nb, c, h, wd) = (xs[0], xs[1], xs[2], xs[3]);
        let (co, ci, kh, kw) = (ws[0], ws[1], ws[2], ws[3]);
        if ci != c {
            return Err(err(p, node, format!("weights {ws:?} do not fit input {xs:?}")));
        }
        let st = attr_ints(node, "strides").unwrap_or(vec![1, 1]);
        let dl = attr_ints(node, "dilations").unwrap_or(vec![1, 1]);
        let pd = attr_ints(node, "pads").unwrap_or(vec![0, 0, 0, 0]);
        if st.len() != 2 || dl.len() != 2 || pd.len() != 4 || st.iter().chain(&dl).any(|&v| v < 1) {
            return Err(err(p, node, "bad strides, dilations or pads"));
        }
        let [sh, sw, dh, dw] = [st[0], st[1], dl[0], dl[1]];
        let (pt, pl) = (pd[0], pd[1]);
        let oh = (h as i64 + pd[0] + pd[2] - dh * (kh as i64 - 1) - 1) / sh + 1;
        let ow = (wd as i64 + pd[1] + pd[3] - dw * (kw as i64 - 1) - 1) / sw + 1;
        if oh < 1 || ow < 1 {
            return Err(err(p, node, "empty output"));
        }
        let (oh, ow) = (oh as usize, ow as usize);
        let (pos, k) = (oh * ow, c * kh * kw);
        let wt = transpose2(&w, co, k); // [k, co]
        let bias = match self.opt_val(node, 2) {
            Some(_) => Some(self.consts(node, 2)?.0),
            None => None,
        };
        let w = kernels::pack_b(&wt, k, co, 1.0);
        let prod = self.new_slot(nb * pos * co);
        let label = node_label(node);
        if pd.iter().all(|&v| v == 0) {
            // Patches in place: position (b, oy, ox) starts at x[b, 0, oy*sh, ox*sw].
            let mut bases = Vec::with_capacity(nb * pos);
            for b in 0..nb {
                for oy in 0..oh {
                    for ox in 0..ow {
                        bases.push(((b * c * h) + oy * sh as usize) * wd + ox * sw as usize);
                    }
                }
            }
            let mut offsets = Vec::with_capacity(k);
            for ch in 0..c {
                for ky in 0..kh {
                    for kx in 0..kw {
                        offsets.push((ch * h + ky * dh as usize) * wd + kx * dw as usize);
                    }
                }
            }
            let u32s = |v: Vec<usize>| v.into_iter().map(|x| x as u32).collect();
            let (bases, offsets) = (u32s(bases), u32s(offsets));
            self.steps.push(Step::Conv { x, bases, offsets, w, n: co, bias, act: None, out: prod });
            self.step_names.push((label.clone(), "Conv".into()));
        } else {
            // Padded: im2col through a gather table (padding reads 0), then the product.
            let mut table = Vec::with_capacity(nb * pos * k);
            for b in 0..nb {
                for oy in 0..oh as i64 {
                    for ox in 0..ow as i64 {
                        for ch in 0..c {
                            for ky in 0..kh as i64 {
                                for kx in 0..kw as i64 {
                                    let iy = oy * sh - pt + ky * dh;
                                    let ix = ox * sw - pl + kx * dw;
                                    let inside =
                                        (0..h as i64).contains(&iy) && (0..wd as i64).contains(&ix);
                                    table.push(if inside {
                                        (((b * c + ch) * h + iy as usize) * wd + ix as usize) as u32
                                    } else {
                                        ZERO
                                    });
                                }
                            }
                        }
                    }
                }
            }
            let col = self.new_slot(table.len());
            self.steps.push(Step::Gather { x, table, out: col });
            self.step_names.push((label.clone(), "Conv.im2col".into()));
            let m = nb * pos;
            self.steps.push(Step::Gemm { a: col, m, k, n: co, w, bias, act: None, out: prod });
            self.step_names.push((label, "Conv.gemm".into()));
        }
        let g = self.steps.len() - 1;
        // Back to NCHW: out[(b, o, q)] = prod[(b, q, o)].
        let out = self.new_slot(nb * co * pos);
        let back = Step::Transpose2 { x: prod, rows: pos, cols: co, out };
        self.push(node, back, vec![nb, co, oh, ow]);
        self.gemm_of.insert(node.output[0].clone(), g);
        Ok(())
    }
}

/// `[r x c]` row-major to `[c x r]`.
fn transpose2(x: &[f32], r: usize, c: usize) -> Vec<f32> {
    let mut t = vec![0.0; r * c];
    for i in 0..r {
        for j in 0..c {
            t[j * r + i] = x[i * c + j];
        }
    }
    t
}

fn broadcast(a: &[usize], b: &[usize]) -> Option<Vec<usize>> {
    let rank = a.len().max(b.len());
    (0..rank)
        .map(|i| {
            let x = if i + a.len() >= rank { a[i + a.len() - rank] } else { 1 };
            let y = if i + b.len() >= rank { b[i + b.len() - rank] } else { 1 };
            match (x, y) {
                (x, y) if x == y => Some(x),
                (1, y) => Some(y),
                (x, 1) => Some(x),
                _ => None,
            }
        })
        .collect()
}

impl NativeEngine {
    /// Loads and plans `path` with every input fixed to its declared shape (or the one in
    /// `shapes`, by name, for inputs without a concrete declared shape).
    pub fn load(path: &Path, shapes: &[(&str, &[usize])]) -> Result<NativeEngine, PolicyError> {
        let p = path.display().to_string();
        let proto = tract_onnx::onnx().proto_model_for_path(path).map_err(|e| model_err(&p, e))?;
        let graph = proto.graph.as_ref().ok_or_else(|| model_err(&p, "no graph"))?;
        let opset = proto
            .opset_import
            .iter()
            .find(|o| o.domain.is_empty() || o.domain == "ai.onnx")
            .map_or(13, |o| o.version);
        let mut uses: HashMap<String, usize> = HashMap::new();
        for n in &graph.node {
            for i in n.input.iter().filter(|i| !i.is_empty()) {
                *uses.entry(i.clone()).or_default() += 1;
            }
        }
        let graph_outputs: Vec<String> = graph.output.iter().map(|o| o.name.clone()).collect();
        for o in &graph_outputs {
            *uses.entry(o.clone()).or_default() += 1;
        }
        let mut planner = Planner {
            path: &p,
            opset,
            model_dir: path.parent().map(|d| d.display().to_string()),
            vals: HashMap::new(),
            slots: Vec::new(),
            steps: Vec::new(),
            step_names: Vec::new(),
            uses,
            root: HashMap::new(),
            gemm_of: HashMap::new(),
            gemm_direct: HashMap::new(),
        };
        for t in &graph.initializer {
            let v = planner.load_tensor(t)?;
            planner.vals.insert(t.name.clone(), v);
        }
        let mut inputs = Vec::new();
        let mut input_slots = Vec::new();
        let inits: std::collections::HashSet<&str> =
            graph.initializer.iter().map(|t| t.name.as_str()).collect();
        for vi in graph.input.iter().filter(|i| !inits.contains(i.name.as_str())) {
            let name = vi.name.clone();
            let tt = match vi.r#type.as_ref().and_then(|t| t.value.as_ref()) {
                Some(type_proto::Value::TensorType(t)) => t,
                _ => return Err(model_err(&p, format!("input `{name}` is not a tensor"))),
            };
            if tt.elem_type != 1 {
                return Err(model_err(&p, format!("input `{name}` is not f32")));
            }
            let declared: Option<Vec<usize>> = tt.shape.as_ref().and_then(|s| {
                s.dim
                    .iter()
                    .map(|d| match d.value {
                        Some(dimension::Value::DimValue(v)) if v > 0 => Some(v as usize),
                        _ => None,
                    })
                    .collect()
            });
            let shape = input_shape(&p, &name, declared, shapes)?;
            let slot = planner.new_slot(shape.iter().product());
            planner.vals.insert(name.clone(), Val::Slot { slot, shape: shape.clone() });
            inputs.push((name, shape));
            input_slots.push(slot);
        }
        for node in &graph.node {
            planner.plan(node)?;
        }
        let mut output_slots = Vec::new();
        for o in &graph_outputs {
            let v = planner
                .vals
                .get(o)
                .cloned()
                .ok_or_else(|| model_err(&p, format!("output `{o}` is never computed")))?;
            output_slots.push(match v {
                Val::Slot { slot, .. } => slot,
                Val::Const { data, .. } => {
                    let s = planner.new_slot(0);
                    planner.slots[s] = data;
                    s
                }
                Val::Ints { .. } => {
                    return Err(model_err(&p, format!("output `{o}` is an integer tensor")));
                }
            });
        }
        let Planner { slots, steps, step_names, .. } = planner;
        Ok(NativeEngine {
            path: p,
            inputs,
            input_slots,
            outputs: graph_outputs,
            output_slots,
            slots,
            steps,
            step_names,
        })
    }

    /// The path the model was loaded from.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The model's inputs: name and shape.
    pub fn inputs(&self) -> &[(String, Vec<usize>)] {
        &self.inputs
    }

    /// The model's output names.
    pub fn outputs(&self) -> &[String] {
        &self.outputs
    }

    /// Number of values of output `i`.
    pub fn output_len(&self, i: usize) -> usize {
        self.slots[self.output_slots[i]].len()
    }

    /// Writes model input `i`.
    pub fn set_input(&mut self, i: usize, values: &[f32]) -> Result<(), PolicyError> {
        let dst = &mut self.slots[self.input_slots[i]];
        if dst.len() != values.len() {
            return Err(PolicyError::BadInput(format!(
                "input `{}` needs {} values, got {}",
                self.inputs[i].0,
                dst.len(),
                values.len()
            )));
        }
        dst.copy_from_slice(values);
        Ok(())
    }

    /// Writes `inputs`; `inputs[k]` is model input `map[k]`.
    pub fn set_inputs(&mut self, map: &[usize], inputs: &[&[f32]]) -> Result<(), PolicyError> {
        if inputs.len() != map.len() {
            return Err(PolicyError::BadInput(format!(
                "{} inputs for {} bound model inputs",
                inputs.len(),
                map.len()
            )));
        }
        for (&ix, values) in map.iter().zip(inputs) {
            self.set_input(ix, values)?;
        }
        Ok(())
    }

    /// Runs every step.
    pub fn run(&mut self) {
        for step in &self.steps {
            let o = step.out();
            let mut out = std::mem::take(&mut self.slots[o]);
            step.run(&self.slots, &mut out);
            self.slots[o] = out;
        }
    }

    /// Output `i` of the last run.
    pub fn output(&self, i: usize) -> &[f32] {
        &self.slots[self.output_slots[i]]
    }

    /// Mean time of each step over `runs` runs (inputs as set), slowest first.
    pub fn profile(&mut self, runs: usize) -> Vec<NodeTime> {
        let mut total = vec![0.0f64; self.steps.len()];
        for _ in 0..runs {
            for (s, step) in self.steps.iter().enumerate() {
                let t0 = std::time::Instant::now();
                let o = step.out();
                let mut out = std::mem::take(&mut self.slots[o]);
                step.run(&self.slots, &mut out);
                self.slots[o] = out;
                total[s] += t0.elapsed().as_secs_f64();
            }
        }
        let mut rows: Vec<NodeTime> = self
            .steps
            .iter()
            .zip(&self.step_names)
            .zip(&total)
            .map(|((step, (name, op)), t)| NodeTime {
                op: step.kind().to_string(),
                detail: op.clone(),
                node: name.clone(),
                output: format!("{} values", self.slots[step.out()].len()),
                micros: t / runs.max(1) as f64 * 1e6,
            })
            .collect();
        rows.sort_by(|a, b| b.micros.total_cmp(&a.micros));
        rows
    }
}
