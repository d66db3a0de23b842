//! The native engine: a fixed-shape executor for the ONNX operators that MLP, CNN and
//! transformer policies are made of, planned once at load and run with no allocation.
//!
//! At load the graph (parsed by tract-onnx's protobuf reader) becomes a flat list of steps over
//! buffers sized once: reshapes become views of the same buffer; slices, gathers, splits,
//! expands, transposes and padding become copy runs or gather tables; every product with
//! constant weights becomes one matrix product against weights packed at load, with the
//! following bias add and activation fused in. Convolutions read their patches in place (a
//! padded one from a zero-padded copy of its input) and are transposed back to NCHW. Shape
//! arithmetic (`Shape`, integer `Gather`/`Concat`/`Unsqueeze`..., `ConstantOfShape`) and any
//! operator whose inputs are all constants is computed at load. Two decompositions torch writes
//! are recognized and run as one step each, with the same operations in the same order:
//! LayerNorm below opset 17 (ReduceMean, Sub, Pow 2, ReduceMean, Add eps, Sqrt, Div, Mul, Add)
//! and exact GELU (Div sqrt 2, Erf, Add 1, Mul x, Mul 0.5).
//!
//! Supported: [`SUPPORTED`]. Anything else is refused at load with the operator and node named;
//! such a model runs on tract (`engine: tract`, the default, or `engine: auto`).
//!
//! Booleans (comparisons, `Where` conditions, `Cast` to bool) live in f32 buffers as 0 and 1.
//!
//! Pruning ([`NativeEngine::prune`]): the plan made at load computes every output from every
//! node; asked for some outputs or slices of them, the engine follows each slice back to the
//! tensor it is a contiguous part of (the slice resolution both engines share: identities,
//! reshapes, concatenations) and plans again only the nodes those tensors depend on. The graph
//! is kept for that (its weights stay in memory next to the packed ones). The steps are the
//! same as in the plan of every node (same fusions: readers are counted over the whole graph;
//! see `Source::plan`), so a pruned output has the same bits.
//!
//! What it does not do: no dynamic shapes, no integer or f16 tensors at run time (integers only
//! as constants: shapes, indices, axes), no recurrent operators (the unitree LSTM runs on
//! tract).

mod fuse;
mod kernels;
mod ops;

use std::{collections::HashMap, ops::Range, path::Path};

use fuse::Item;
use kernels::Act;
use tract_onnx::{
    pb::{self, tensor_shape_proto::dimension, type_proto},
    prelude::*,
};

use crate::{
    PolicyError,
    model::{NodeTime, Producer, input_shape, model_err, resolve_slice},
};

/// A planned model.
pub struct NativeEngine {
    path: String,
    inputs: Vec<(String, Vec<usize>)>,
    outputs: Vec<String>,
    /// Number of values of each output.
    output_lens: Vec<usize>,
    source: Source,
    plan: Plan,
}

/// The graph, kept to plan it again for other outputs ([`NativeEngine::prune`]), and what the
/// plan of every node learnt about it.
struct Source {
    graph: pb::GraphProto,
    opset: i64,
    model_dir: Option<String>,
    /// The node that makes each value.
    producers: HashMap<String, usize>,
    /// Every value's shape.
    shapes: HashMap<String, Vec<usize>>,
    /// The views the plan of every node made: (item, source value, view value), in order.
    views: Vec<(usize, String, String)>,
}

/// Steps over buffers sized once, computing some values of the graph.
struct Plan {
    /// The values computed, by name.
    targets: Vec<String>,
    /// Their buffers.
    target_slots: Vec<usize>,
    /// Each model input's buffer.
    input_slots: Vec<usize>,
    /// Whether a step or a target reads each model input.
    reads: Vec<bool>,
    slots: Vec<Vec<f32>>,
    steps: Vec<Step>,
    /// The ONNX node each step comes from (for [`NativeEngine::profile`]).
    step_names: Vec<(String, String)>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    Less,
    Greater,
    LessOrEqual,
    GreaterOrEqual,
    Equal,
}

impl BinOp {
    fn of(op: &str) -> Option<BinOp> {
        Some(match op {
            "Add" => BinOp::Add,
            "Sub" => BinOp::Sub,
            "Mul" => BinOp::Mul,
            "Div" => BinOp::Div,
            "Pow" => BinOp::Pow,
            "Less" => BinOp::Less,
            "Greater" => BinOp::Greater,
            "LessOrEqual" => BinOp::LessOrEqual,
            "GreaterOrEqual" => BinOp::GreaterOrEqual,
            "Equal" => BinOp::Equal,
            _ => return None,
        })
    }

    #[inline(always)]
    fn apply(self, a: f32, b: f32) -> f32 {
        let bool = |c: bool| if c { 1.0 } else { 0.0 };
        match self {
            BinOp::Add => a + b,
            BinOp::Sub => a - b,
            BinOp::Mul => a * b,
            BinOp::Div => a / b,
            BinOp::Pow => a.powf(b),
            BinOp::Less => bool(a < b),
            BinOp::Greater => bool(a > b),
            BinOp::LessOrEqual => bool(a <= b),
            BinOp::GreaterOrEqual => bool(a >= b),
            BinOp::Equal => bool(a == b),
        }
    }

    /// On integer constants (shape arithmetic); comparisons give 0 or 1.
    fn apply_int(self, a: i64, b: i64) -> Option<i64> {
        Some(match self {
            BinOp::Add => a.checked_add(b)?,
            BinOp::Sub => a.checked_sub(b)?,
            BinOp::Mul => a.checked_mul(b)?,
            BinOp::Div => a.checked_div(b)?,
            BinOp::Pow => a.checked_pow(u32::try_from(b).ok()?)?,
            BinOp::Less => (a < b) as i64,
            BinOp::Greater => (a > b) as i64,
            BinOp::LessOrEqual => (a <= b) as i64,
            BinOp::GreaterOrEqual => (a >= b) as i64,
            BinOp::Equal => (a == b) as i64,
        })
    }

    /// True for the comparisons (their result is a boolean).
    fn is_comparison(self) -> bool {
        !matches!(self, BinOp::Add | BinOp::Sub | BinOp::Mul | BinOp::Div | BinOp::Pow)
    }
}

/// `out[i] = op(a[i], b[i])` with the operator matched once, so each loop vectorizes.
fn binary_same(op: BinOp, a: &[f32], b: &[f32], out: &mut [f32]) {
    macro_rules! each {
        ($($v:ident),*) => {
            match op {
                $(BinOp::$v => {
                    for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
                        *o = BinOp::$v.apply(*x, *y);
                    }
                })*
            }
        };
    }
    each!(Add, Sub, Mul, Div, Pow, Less, Greater, LessOrEqual, GreaterOrEqual, Equal)
}

/// `out[i] = op(x[i], c)` (or `op(c, x[i])` when `left`).
fn binary_scalar(op: BinOp, x: &[f32], c: f32, left: bool, out: &mut [f32]) {
    macro_rules! each {
        ($($v:ident),*) => {
            match (op, left) {
                $((BinOp::$v, false) => {
                    for (o, x) in out.iter_mut().zip(x) {
                        *o = BinOp::$v.apply(*x, c);
                    }
                }
                (BinOp::$v, true) => {
                    for (o, x) in out.iter_mut().zip(x) {
                        *o = BinOp::$v.apply(c, *x);
                    }
                })*
            }
        };
    }
    each!(Add, Sub, Mul, Div, Pow, Less, Greater, LessOrEqual, GreaterOrEqual, Equal)
}

/// The ONNX operators the planner handles.
pub const SUPPORTED: &[&str] = &[
    "Constant",
    "ConstantOfShape",
    "Identity",
    "Shape",
    "Cast",
    "Reshape",
    "Flatten",
    "Squeeze",
    "Unsqueeze",
    "Expand",
    "Slice",
    "Gather",
    "Split",
    "Concat",
    "Transpose",
    "Gemm",
    "MatMul",
    "Conv",
    "Add",
    "Sub",
    "Mul",
    "Div",
    "Pow",
    "Less",
    "Greater",
    "LessOrEqual",
    "GreaterOrEqual",
    "Equal",
    "Where",
    "Relu",
    "Elu",
    "Tanh",
    "Sigmoid",
    "Erf",
    "Exp",
    "Sqrt",
    "Neg",
    "Abs",
    "Reciprocal",
    "Softmax",
    "LayerNormalization",
    "ReduceMean",
];

/// `u32::MAX` in a gather table reads as 0 (convolution padding).
const ZERO: u32 = u32::MAX;

enum Step {
    /// `out[m x n] = a[m x k] * w (+ bias)`, then `act`; `w` packed in panels of `nr` columns.
    Gemm {
        a: usize,
        m: usize,
        k: usize,
        n: usize,
        nr: usize,
        w: Vec<f32>,
        bias: Option<Vec<f32>>,
        act: Option<Act>,
        out: usize,
    },
    /// A convolution as a product with its patches read in place:
    /// `out[q x n] = patch(q) * w (+ bias)`, then `act` (`q` = batch x output positions).
    Conv {
        x: usize,
        bases: Vec<u32>,
        offsets: Vec<u32>,
        w: Vec<f32>,
        n: usize,
        nr: usize,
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
    /// `out[i] = x[table[i]]` ([`ZERO`] reads 0).
    Gather {
        x: usize,
        table: Vec<u32>,
        out: usize,
    },
    /// Runs `[src, dst, len]`: `out[dst..dst + len] = x[src..src + len]`. What no run writes
    /// keeps the 0 it was made with (the buffer is this step's alone).
    Copy {
        x: usize,
        runs: Vec<[u32; 3]>,
        out: usize,
    },
    /// Batched product of two run-time tensors, `b` packed into panels of
    /// [`kernels::NR16`] columns (by a gather step); a stride of 0 broadcasts that side.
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
    /// `op(x, c)`, or `op(c, x)` when `left`, with a constant scalar `c`.
    Scalar {
        op: BinOp,
        x: usize,
        c: f32,
        left: bool,
        out: usize,
    },
    /// `c != 0 ? a : b`, broadcasting through index tables.
    Where {
        c: usize,
        a: usize,
        b: usize,
        idx: [Option<Vec<u32>>; 3],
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
    /// Rows of `d` ([`kernels::layer_norm`]).
    LayerNorm {
        x: usize,
        d: usize,
        g: Option<Vec<f32>>,
        b: Option<Vec<f32>>,
        eps: f32,
        div: bool,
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
            | Step::Copy { out, .. }
            | Step::BatchMatMul { out, .. }
            | Step::Binary { out, .. }
            | Step::Scalar { out, .. }
            | Step::Where { out, .. }
            | Step::Unary { out, .. }
            | Step::Concat { out, .. }
            | Step::LayerNorm { out, .. }
            | Step::Softmax { out, .. }
            | Step::Reduce { out, .. } => *out,
        }
    }

    /// The buffers the step reads.
    fn inputs(&self) -> Vec<usize> {
        match self {
            Step::Gemm { a, .. } => vec![*a],
            Step::Conv { x, .. }
            | Step::Transpose2 { x, .. }
            | Step::Gather { x, .. }
            | Step::Copy { x, .. }
            | Step::Scalar { x, .. }
            | Step::Unary { x, .. }
            | Step::LayerNorm { x, .. }
            | Step::Softmax { x, .. }
            | Step::Reduce { x, .. } => vec![*x],
            Step::BatchMatMul { a, b, .. } | Step::Binary { a, b, .. } => vec![*a, *b],
            Step::Where { c, a, b, .. } => vec![*c, *a, *b],
            Step::Concat { parts, .. } => parts.iter().map(|(s, _)| *s).collect(),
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
            Step::Copy { .. } => "Copy",
            Step::BatchMatMul { .. } => "BatchMatMul",
            Step::Binary { .. } => "Binary",
            Step::Scalar { .. } => "Scalar",
            Step::Where { .. } => "Where",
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
            Step::Gemm { a, m, k, n, nr, w, bias, act, .. } => {
                let (a, bias) = (&slots[*a], bias.as_deref());
                if *nr == kernels::NR16 {
                    kernels::gemm16(a, *m, *k, w, *n, bias, out);
                } else {
                    kernels::gemm(a, *m, *k, w, *n, bias, out);
                }
                if let Some(act) = act {
                    act.apply(out);
                }
            }
            Step::Conv { x, bases, offsets, w, n, nr, bias, act, .. } => {
                let (x, bias) = (&slots[*x], bias.as_deref());
                if *nr == kernels::NR16 {
                    kernels::conv_gemm16(x, bases, offsets, w, *n, bias, out);
                } else {
                    kernels::conv_gemm(x, bases, offsets, w, *n, bias, out);
                }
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
            Step::Gather { x, table, .. } => kernels::gather(&slots[*x], table, out),
            Step::Copy { x, runs, .. } => {
                let x = &slots[*x];
                for &[src, dst, len] in runs {
                    let (s, d, l) = (src as usize, dst as usize, len as usize);
                    out[d..d + l].copy_from_slice(&x[s..s + l]);
                }
            }
            Step::BatchMatMul { a, b, batch, m, k, n, a_stride, b_stride, .. } => {
                let (a, b) = (&slots[*a], &slots[*b]);
                let packed = n.div_ceil(kernels::NR16) * kernels::NR16 * k;
                for t in 0..*batch {
                    let a = &a[t * a_stride..t * a_stride + m * k];
                    let b = &b[t * b_stride..t * b_stride + packed];
                    kernels::gemm16(a, *m, *k, b, *n, None, &mut out[t * m * n..(t + 1) * m * n]);
                }
            }
            Step::Binary { op, a, b, a_idx, b_idx, .. } => {
                let (a, b) = (&slots[*a], &slots[*b]);
                match (a_idx, b_idx) {
                    (None, None) => binary_same(*op, a, b, out),
                    _ => {
                        for (i, o) in out.iter_mut().enumerate() {
                            let ia = a_idx.as_ref().map_or(i, |t| t[i] as usize);
                            let ib = b_idx.as_ref().map_or(i, |t| t[i] as usize);
                            *o = op.apply(a[ia], b[ib]);
                        }
                    }
                }
            }
            Step::Scalar { op, x, c, left, .. } => binary_scalar(*op, &slots[*x], *c, *left, out),
            Step::Where { c, a, b, idx, .. } => {
                let (c, a, b) = (&slots[*c], &slots[*a], &slots[*b]);
                let at = |k: usize, i: usize| idx[k].as_ref().map_or(i, |t| t[i] as usize);
                for (i, o) in out.iter_mut().enumerate() {
                    *o = if c[at(0, i)] != 0.0 { a[at(1, i)] } else { b[at(2, i)] };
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
            Step::LayerNorm { x, d, g, b, eps, div, .. } => {
                kernels::layer_norm(&slots[*x], *d, g.as_deref(), b.as_deref(), *eps, *div, out)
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
    /// A constant f32 (or boolean, as 0 and 1) tensor, materialized into a buffer only when a
    /// step reads it.
    Const { data: Vec<f32>, shape: Vec<usize> },
    /// A constant integer tensor (shapes, axes, indices).
    Ints { data: Vec<i64>, shape: Vec<usize> },
}

impl Val {
    fn shape(&self) -> &[usize] {
        match self {
            Val::Slot { shape, .. } | Val::Const { shape, .. } | Val::Ints { shape, .. } => shape,
        }
    }

    fn is_const(&self) -> bool {
        !matches!(self, Val::Slot { .. })
    }

    /// The same value with another shape (same element count).
    fn with_shape(self, shape: Vec<usize>) -> Val {
        match self {
            Val::Slot { slot, .. } => Val::Slot { slot, shape },
            Val::Const { data, .. } => Val::Const { data, shape },
            Val::Ints { data, .. } => Val::Ints { data, shape },
        }
    }
}

struct Planner<'a> {
    path: &'a str,
    opset: i64,
    model_dir: Option<String>,
    vals: HashMap<String, Val>,
    /// Constants already copied into a buffer (by value name).
    materialized: HashMap<String, usize>,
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
    /// Data-movement steps folded into a later gather (dropped at the end of planning).
    dead: std::collections::HashSet<usize>,
    /// The item being planned.
    item: usize,
    /// The views made: (item, source value, view value).
    views: Vec<(usize, String, String)>,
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

/// Step `step` (writing a buffer of `len`) as a gather table, when it only moves data.
fn as_table(step: &Step, len: usize) -> Option<(usize, Vec<u32>)> {
    match step {
        Step::Gather { x, table, .. } => Some((*x, table.clone())),
        Step::Copy { x, runs, .. } => {
            let mut t = vec![ZERO; len];
            for &[src, dst, l] in runs {
                for i in 0..l {
                    t[(dst + i) as usize] = src + i;
                }
            }
            Some((*x, t))
        }
        Step::Transpose2 { x, rows, cols, .. } => {
            let block = rows * cols;
            let t = (0..len)
                .map(|i| {
                    let (b, j) = (i / block, i % block);
                    let (c, r) = (j / rows, j % rows);
                    (b * block + r * cols + c) as u32
                })
                .collect();
            Some((*x, t))
        }
        _ => None,
    }
}

/// The step that writes `out[i] = x[table[i]]`: copy runs when the table is made of long
/// contiguous stretches (slices, camera selects, padding), else a gather.
fn gather_step(x: usize, table: Vec<u32>, out: usize) -> Step {
    let mut runs: Vec<[u32; 3]> = Vec::new();
    for (dst, &src) in table.iter().enumerate() {
        if src == ZERO {
            continue;
        }
        match runs.last_mut() {
            Some([s, d, l]) if *s + *l == src && *d + *l == dst as u32 => *l += 1,
            _ => runs.push([src, dst as u32, 1]),
        }
    }
    if runs.len() * 16 <= table.len() {
        Step::Copy { x, runs, out }
    } else {
        Step::Gather { x, table, out }
    }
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
        let name = node.input.get(i).cloned().unwrap_or_default();
        self.slot_of(node, &name)
    }

    /// The buffer of value `name` (read by `node`), materializing a constant.
    fn slot_of(
        &mut self,
        node: &pb::NodeProto,
        name: &str,
    ) -> Result<(usize, Vec<usize>), PolicyError> {
        let v = self
            .vals
            .get(name)
            .ok_or_else(|| err(self.path, node, format!("unknown value `{name}`")))?;
        match v {
            Val::Slot { slot, shape } => Ok((*slot, shape.clone())),
            Val::Const { data, shape } => {
                let shape = shape.clone();
                if let Some(&s) = self.materialized.get(name) {
                    return Ok((s, shape));
                }
                let data = data.clone();
                let s = self.new_slot(0);
                self.slots[s] = data;
                self.materialized.insert(name.to_string(), s);
                Ok((s, shape))
            }
            Val::Ints { .. } => Err(err(
                self.path,
                node,
                format!(
                    "`{name}` is an integer tensor, which the native engine only has as a constant"
                ),
            )),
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

    /// Input `i` as constant integers, or None when the input is absent.
    fn opt_ints(&self, node: &pb::NodeProto, i: usize) -> Result<Option<Vec<i64>>, PolicyError> {
        match node.input.get(i).filter(|n| !n.is_empty()) {
            Some(_) => self.ints(node, i).map(Some),
            None => Ok(None),
        }
    }

    /// `out[i] = value[table[i]]` for value `name` in buffer `slot`: when only this node reads
    /// the value and a copy, gather or transpose made it, the two tables become one (read
    /// from that step's source) and the step is dropped.
    fn compose(&mut self, name: &str, slot: usize, table: Vec<u32>) -> (usize, Vec<u32>) {
        if !self.single_use(name) {
            return (slot, table);
        }
        let Some(ix) = self.steps.iter().rposition(|s| s.out() == slot) else {
            return (slot, table);
        };
        let Some((src, inner)) = as_table(&self.steps[ix], self.slots[slot].len()) else {
            return (slot, table);
        };
        self.dead.insert(ix);
        let t = table.iter().map(|&i| if i == ZERO { ZERO } else { inner[i as usize] }).collect();
        (src, t)
    }

    fn push(&mut self, node: &pb::NodeProto, step: Step, shape: Vec<usize>) -> usize {
        let name = node.output.first().cloned().unwrap_or_default();
        self.push_as(node, &node.op_type, step, &name, shape)
    }

    /// Adds `step` (from `node`, shown as `op` in profiles) writing value `name`.
    fn push_as(
        &mut self,
        node: &pb::NodeProto,
        op: &str,
        step: Step,
        name: &str,
        shape: Vec<usize>,
    ) -> usize {
        let out = step.out();
        self.steps.push(step);
        self.step_names.push((node_label(node), op.to_string()));
        self.vals.insert(name.to_string(), Val::Slot { slot: out, shape });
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

    /// Value `out` is `v`, a view of value `src` (same buffer, same element order).
    fn view(&mut self, src: &str, out: &str, v: Val) {
        if let Some(&g) = self.gemm_of.get(src) {
            self.gemm_of.insert(out.to_string(), g);
        }
        if let Some(&g) = self.gemm_direct.get(src) {
            self.gemm_direct.insert(out.to_string(), g);
        }
        self.count_view(src, out);
        self.views.push((self.item, src.to_string(), out.to_string()));
        self.vals.insert(out.to_string(), v);
    }

    /// A view shares its source's buffer: its readers count as readers of the root (and the
    /// view itself no longer does).
    fn count_view(&mut self, src: &str, out: &str) {
        let root = self.root_of(src);
        let u = self.uses.get(out).copied().unwrap_or(0);
        let r = self.uses.entry(root.clone()).or_default();
        *r = (*r + u).saturating_sub(1);
        self.root.insert(out.to_string(), root);
    }

    fn load_tensor(&self, t: &pb::TensorProto) -> Result<Val, PolicyError> {
        let e = |m: String| PolicyError::Model(format!("{}: tensor `{}`: {m}", self.path, t.name));
        // FLOAT, INT32, INT64, BOOL, FLOAT16, DOUBLE
        if ![1, 6, 7, 9, 10, 11].contains(&t.data_type) {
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

    /// Plans one item: an ONNX node or a recognized decomposition.
    fn plan_item(&mut self, item: &Item) -> Result<(), PolicyError> {
        match item {
            Item::Node(node) => self.plan(node),
            Item::Gelu { first, x, out, div, add, mul } => {
                let act = Act::Gelu { div: *div, add: *add, mul: *mul };
                self.activation(first, "Gelu (Div, Erf, Add, Mul, Mul)", act, x, out)
            }
            Item::LayerNorm { first, x, g, b, eps, out } => {
                let (xs, shape) = self.slot_of(first, x)?;
                let d = shape.last().copied().unwrap_or(1);
                let row = |name: &Option<String>| -> Result<Option<Vec<f32>>, PolicyError> {
                    let Some(name) = name else { return Ok(None) };
                    match self.vals.get(name) {
                        Some(Val::Const { data, .. }) if data.len() == d => Ok(Some(data.clone())),
                        Some(Val::Const { data, .. }) if data.len() == 1 => {
                            Ok(Some(vec![data[0]; d]))
                        }
                        _ => Err(err(self.path, first, format!("`{name}` is not a row of {d}"))),
                    }
                };
                let (g, b) = (row(g)?, row(b)?);
                let o = self.new_slot(shape.iter().product());
                let step = Step::LayerNorm { x: xs, d, g, b, eps: *eps, div: true, out: o };
                let op = "LayerNorm (ReduceMean, Sub, Pow, ReduceMean, Add, Sqrt, Div, Mul, Add)";
                self.push_as(first, op, step, out, shape);
                Ok(())
            }
        }
    }

    /// `out = act(x)`: fused into the product that makes `x` when it is its only reader.
    fn activation(
        &mut self,
        node: &pb::NodeProto,
        op: &str,
        act: Act,
        x: &str,
        out: &str,
    ) -> Result<(), PolicyError> {
        match self.vals.get(x) {
            Some(Val::Const { data, shape }) => {
                let (mut data, shape) = (data.clone(), shape.clone());
                act.apply(&mut data);
                self.vals.insert(out.to_string(), Val::Const { data, shape });
                return Ok(());
            }
            Some(Val::Ints { .. }) => {
                return Err(err(self.path, node, "an integer input is not supported"));
            }
            _ => {}
        }
        if let Some(&g) = self.gemm_of.get(x)
            && self.single_use(x)
            && let Step::Gemm { act: slot_act @ None, .. } | Step::Conv { act: slot_act @ None, .. } =
                &mut self.steps[g]
        {
            *slot_act = Some(act);
            if let Some(v) = self.vals.get(x).cloned() {
                self.vals.insert(out.to_string(), v);
            }
            return Ok(());
        }
        let (xs, shape) = self.slot_of(node, x)?;
        let o = self.new_slot(shape.iter().product());
        self.push_as(node, op, Step::Unary { act, x: xs, out: o }, out, shape);
        Ok(())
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
        if used_outputs > 0 && node.op_type != "Split" {
            return Err(err(p, node, "only the first output is supported"));
        }
        match node.op_type.as_str() {
            "Constant" => {
                let v = self.constant(node)?;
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
                let src = node.input[0].clone();
                self.view(&src, &out_name, v.with_shape(new_shape));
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
                let nr = kernels::panel_width(n);
                let w = kernels::pack_b(&b, k, n, attr_f(node, "alpha", 1.0), nr);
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
                let s = Step::Gemm { a, m, k, n, nr, w, bias, act: None, out };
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
                    let nr = kernels::panel_width(n);
                    let w = kernels::pack_b(data, k, n, 1.0, nr);
                    let rows = abatch * m;
                    let out = self.new_slot(rows * n);
                    let s = Step::Gemm { a, m: rows, k, n, nr, w, bias: None, act: None, out };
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
                    // Pack each of b's matrices into panels (one gather, folded with the
                    // transpose or select that made b).
                    let one = kernels::pack_table(k, n, kernels::NR16);
                    let mut table = Vec::with_capacity(bbatch * one.len());
                    for t in 0..bbatch {
                        table
                            .extend(one.iter().map(|i| i.map_or(ZERO, |i| (t * k * n + i) as u32)));
                    }
                    let b_stride = if bbatch == 1 { 0 } else { one.len() };
                    let (src, table) = self.compose(&node.input[1].clone(), b, table);
                    let packed = self.new_slot(table.len());
                    self.steps.push(Step::Gather { x: src, table, out: packed });
                    self.step_names.push((node_label(node), "MatMul.pack".into()));
                    let b = packed;
                    let out = self.new_slot(batch * m * n);
                    let s = Step::BatchMatMul { a, b, batch, m, k, n, a_stride, b_stride, out };
                    self.push(node, s, out_shape);
                }
            }
            "Conv" => self.conv(node)?,
            op if BinOp::of(op).is_some() => {
                if node.op_type == "Add" && self.fuse_bias(node)? {
                    return Ok(());
                }
                let op = BinOp::of(op).ok_or_else(|| err(p, node, "not a binary operator"))?;
                self.binary(node, op)?;
            }
            "Relu" | "Elu" | "Tanh" | "Sigmoid" | "Erf" | "Exp" | "Sqrt" | "Neg" | "Abs"
            | "Reciprocal" => {
                let act = match node.op_type.as_str() {
                    "Relu" => Act::Relu,
                    "Elu" => Act::Elu(attr_f(node, "alpha", 1.0)),
                    "Tanh" => Act::Tanh,
                    "Sigmoid" => Act::Sigmoid,
                    "Erf" => Act::Erf,
                    "Exp" => Act::Exp,
                    "Sqrt" => Act::Sqrt,
                    "Neg" => Act::Neg,
                    "Abs" => Act::Abs,
                    _ => Act::Reciprocal,
                };
                let src = node.input.first().cloned().unwrap_or_default();
                self.activation(node, &node.op_type, act, &src, &out_name)?;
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
                self.select(node, &v, table, out_shape, &out_name)?;
            }
            "Concat" => {
                let first = self.val(node, 0)?.shape().to_vec();
                let axis = axis_of(attr_i(node, "axis", 0), first.len())
                    .ok_or_else(|| err(p, node, "bad axis"))?;
                let mut out_shape = first.clone();
                out_shape[axis] = 0;
                let mut blocks = Vec::new();
                for i in 0..node.input.len() {
                    let shape = self.val(node, i)?.shape().to_vec();
                    if shape.len() != first.len()
                        || (0..shape.len()).any(|d| d != axis && shape[d] != first[d])
                    {
                        return Err(err(p, node, format!("{shape:?} does not fit {first:?}")));
                    }
                    out_shape[axis] += shape[axis];
                    blocks.push(shape[axis..].iter().product::<usize>());
                }
                let outer: usize = first[..axis].iter().product();
                if let Some(v) = self.fold_concat(node, &blocks, outer, &out_shape)? {
                    self.vals.insert(out_name, v);
                    return Ok(());
                }
                let mut parts = Vec::new();
                for (i, block) in blocks.into_iter().enumerate() {
                    parts.push((self.slot(node, i)?.0, block));
                }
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
                    Some(_) => Some(self.consts(node, 2)?.0),
                    None => None,
                };
                if g.len() != d || b.as_ref().is_some_and(|b| b.len() != d) {
                    return Err(err(p, node, format!("scale/bias must have {d} values")));
                }
                let eps = attr_f(node, "epsilon", 1e-5);
                let out = self.new_slot(shape.iter().product());
                let s = Step::LayerNorm { x, d, g: Some(g), b, eps, div: false, out };
                self.push(node, s, shape);
            }
            "ReduceMean" => {
                let (x, shape) = self.slot(node, 0)?;
                let axes = match attr_ints(node, "axes") {
                    Some(a) => Some(a),
                    None => self.opt_ints(node, 1)?,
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
            "Shape" => self.shape_of(node)?,
            "ConstantOfShape" => self.constant_of_shape(node)?,
            "Cast" => self.cast(node)?,
            "Slice" => self.slice(node)?,
            "Gather" => self.gather(node)?,
            "Split" => self.split(node)?,
            "Expand" => self.expand(node)?,
            "Where" => self.where_(node)?,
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
        if st.len() != 2
            || dl.len() != 2
            || pd.len() != 4
            || st.iter().chain(&dl).any(|&v| v < 1)
            || pd.iter().any(|&v| v < 0)
        {
            return Err(err(p, node, "bad strides, dilations or pads"));
        }
        let [sh, sw, dh, dw] = [st[0], st[1], dl[0], dl[1]].map(|v| v as usize);
        let [pt, pl, pb, pr] = [pd[0], pd[1], pd[2], pd[3]].map(|v| v as usize);
        let (hp, wp) = (h + pt + pb, wd + pl + pr);
        let (ekh, ekw) = (dh * (kh - 1) + 1, dw * (kw - 1) + 1);
        if hp < ekh || wp < ekw {
            return Err(err(p, node, "empty output"));
        }
        let (oh, ow) = ((hp - ekh) / sh + 1, (wp - ekw) / sw + 1);
        let (pos, k) = (oh * ow, c * kh * kw);
        let wt = transpose2(&w, co, k); // [k, co]
        let bias = match self.opt_val(node, 2) {
            Some(_) => Some(self.consts(node, 2)?.0),
            None => None,
        };
        let nr = kernels::panel_width(co);
        let w = kernels::pack_b(&wt, k, co, 1.0, nr);
        let label = node_label(node);
        // A padded convolution reads a zero-padded copy of its input (the padding is never
        // written, so it stays 0).
        let x = if hp != h || wp != wd {
            let mut table = vec![ZERO; nb * c * hp * wp];
            for plane in 0..nb * c {
                for y in 0..h {
                    for xx in 0..wd {
                        let dst = (plane * hp + y + pt) * wp + pl + xx;
                        table[dst] = ((plane * h + y) * wd + xx) as u32;
                    }
                }
            }
            // Folded with the select or transpose that made the input.
            let (src, table) = self.compose(&node.input[0].clone(), x, table);
            let padded = self.new_slot(table.len());
            self.steps.push(gather_step(src, table, padded));
            self.step_names.push((label.clone(), "Conv.pad".into()));
            padded
        } else {
            x
        };
        // Patches in place: position (b, oy, ox) starts at x[b, 0, oy*sh, ox*sw].
        let mut bases = Vec::with_capacity(nb * pos);
        for b in 0..nb {
            for oy in 0..oh {
                for ox in 0..ow {
                    bases.push(((b * c * hp) + oy * sh) * wp + ox * sw);
                }
            }
        }
        let mut offsets = Vec::with_capacity(k);
        for ch in 0..c {
            for ky in 0..kh {
                for kx in 0..kw {
                    offsets.push((ch * hp + ky * dh) * wp + kx * dw);
                }
            }
        }
        let u32s = |v: Vec<usize>| v.into_iter().map(|x| x as u32).collect();
        let (bases, offsets) = (u32s(bases), u32s(offsets));
        let prod = self.new_slot(nb * pos * co);
        let conv = Step::Conv { x, bases, offsets, w, n: co, nr, bias, act: None, out: prod };
        self.steps.push(conv);
        self.step_names.push((label, "Conv".into()));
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

/// Which items of the graph a plan covers.
enum Cover<'v> {
    /// Every item (the plan made at load), recording the views made.
    Every,
    /// Only the items the targets depend on; `views` are those the plan of every item made
    /// (item, source, view), whose use counting is replayed for the items left out.
    Needed(&'v [(usize, String, String)]),
}

/// A plan and what planning learnt about the graph.
struct Planned {
    plan: Plan,
    /// Every value's shape.
    shapes: HashMap<String, Vec<usize>>,
    /// The views made: (item, source value, view value), in planning order.
    views: Vec<(usize, String, String)>,
}

/// The fixed shapes of the graph's inputs (initializers excluded): declared, else from `shapes`.
fn graph_inputs(
    p: &str,
    graph: &pb::GraphProto,
    shapes: &[(&str, &[usize])],
) -> Result<Vec<(String, Vec<usize>)>, PolicyError> {
    let inits: std::collections::HashSet<&str> =
        graph.initializer.iter().map(|t| t.name.as_str()).collect();
    let mut inputs = Vec::new();
    for vi in graph.input.iter().filter(|i| !inits.contains(i.name.as_str())) {
        let name = vi.name.clone();
        let tt = match vi.r#type.as_ref().and_then(|t| t.value.as_ref()) {
            Some(type_proto::Value::TensorType(t)) => t,
            _ => return Err(model_err(p, format!("input `{name}` is not a tensor"))),
        };
        if tt.elem_type != 1 {
            return Err(model_err(p, format!("input `{name}` is not f32")));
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
        let shape = input_shape(p, &name, declared, shapes)?;
        inputs.push((name, shape));
    }
    Ok(inputs)
}

impl Source {
    /// Plans the values `targets` (each computed whole) over `inputs`.
    ///
    /// With [`Cover::Needed`] only the items the targets depend on are planned, and every
    /// decision is the one the plan of every item made: the items are the same (patterns are
    /// recognized on the whole graph), each value's readers are counted over the whole graph,
    /// and a left-out item that made a view has that view counted as then (a view's readers
    /// read its source), so a product fuses the same bias and activation either way and the
    /// plan's steps are the same steps. Last, steps no target depends on are dropped.
    fn plan(
        &self,
        p: &str,
        inputs: &[(String, Vec<usize>)],
        targets: &[String],
        cover: Cover,
    ) -> Result<Planned, PolicyError> {
        let graph = &self.graph;
        let graph_outputs: Vec<String> = graph.output.iter().map(|o| o.name.clone()).collect();
        let mut planner = Planner {
            path: p,
            opset: self.opset,
            model_dir: self.model_dir.clone(),
            vals: HashMap::new(),
            materialized: HashMap::new(),
            slots: Vec::new(),
            steps: Vec::new(),
            step_names: Vec::new(),
            uses: HashMap::new(),
            root: HashMap::new(),
            gemm_of: HashMap::new(),
            gemm_direct: HashMap::new(),
            dead: Default::default(),
            item: 0,
            views: Vec::new(),
        };
        let items = fuse::fuse(graph, &graph_outputs, &|t| match planner.load_tensor(t) {
            Ok(Val::Const { data, shape }) => Some((data, shape)),
            Ok(Val::Ints { data, shape }) => {
                Some((data.iter().map(|&v| v as f32).collect(), shape))
            }
            _ => None,
        });
        for item in &items {
            for i in item.inputs() {
                *planner.uses.entry(i.to_string()).or_default() += 1;
            }
        }
        for o in &graph_outputs {
            *planner.uses.entry(o.clone()).or_default() += 1;
        }
        let keep = match cover {
            Cover::Every => vec![true; items.len()],
            Cover::Needed(_) => needed_items(&items, targets),
        };
        for t in &graph.initializer {
            let v = planner.load_tensor(t)?;
            planner.vals.insert(t.name.clone(), v);
        }
        let mut input_slots = Vec::new();
        for (name, shape) in inputs {
            let slot = planner.new_slot(shape.iter().product());
            planner.vals.insert(name.clone(), Val::Slot { slot, shape: shape.clone() });
            input_slots.push(slot);
        }
        let replay: &[(usize, String, String)] = match cover {
            Cover::Every => &[],
            Cover::Needed(v) => v,
        };
        let mut next_view = 0;
        for (i, item) in items.iter().enumerate() {
            planner.item = i;
            if keep[i] {
                planner.plan_item(item)?;
            }
            while let Some((at, src, out)) = replay.get(next_view).filter(|v| v.0 <= i) {
                if *at == i && !keep[i] {
                    planner.count_view(src, out);
                }
                next_view += 1;
            }
        }
        let mut target_slots = Vec::new();
        for o in targets {
            let v = planner
                .vals
                .get(o)
                .cloned()
                .ok_or_else(|| model_err(p, format!("output `{o}` is never computed")))?;
            target_slots.push(match v {
                Val::Slot { slot, .. } => slot,
                Val::Const { data, .. } => {
                    let s = planner.new_slot(0);
                    planner.slots[s] = data;
                    s
                }
                Val::Ints { .. } => {
                    return Err(model_err(p, format!("output `{o}` is an integer tensor")));
                }
            });
        }
        let shapes = planner.vals.iter().map(|(k, v)| (k.clone(), v.shape().to_vec())).collect();
        let Planner { mut slots, steps, step_names, dead, views, .. } = planner;
        // Backwards from the targets: a step runs when a target depends on what it writes.
        let mut needed = vec![false; slots.len()];
        target_slots.iter().for_each(|&s| needed[s] = true);
        let mut runs = vec![false; steps.len()];
        for (i, step) in steps.iter().enumerate().rev() {
            if !dead.contains(&i) && needed[step.out()] {
                runs[i] = true;
                step.inputs().into_iter().for_each(|s| needed[s] = true);
            }
        }
        let mut kept = Vec::with_capacity(steps.len());
        let mut kept_names = Vec::with_capacity(steps.len());
        for ((step, name), runs) in steps.into_iter().zip(step_names).zip(runs) {
            if runs {
                kept.push(step);
                kept_names.push(name);
            }
        }
        let reads = input_slots.iter().map(|&s| needed[s]).collect();
        // Nothing reads the rest (an input's buffer stays: it is written each step).
        for (s, slot) in slots.iter_mut().enumerate() {
            if !needed[s] && !input_slots.contains(&s) {
                *slot = Vec::new();
            }
        }
        let plan = Plan {
            targets: targets.to_vec(),
            target_slots,
            input_slots,
            reads,
            slots,
            steps: kept,
            step_names: kept_names,
        };
        Ok(Planned { plan, shapes, views })
    }

    /// How value `v` is made, for [`resolve_slice`]: views (identities and reshapes) and
    /// concatenations are followed.
    fn producer(&self, v: &String) -> Producer<String> {
        let Some(node) = self.producers.get(v).and_then(|&i| self.graph.node.get(i)) else {
            return Producer::Other;
        };
        if !(node.domain.is_empty() || node.domain == "ai.onnx") || node.output.first() != Some(v) {
            return Producer::Other;
        }
        match node.op_type.as_str() {
            "Identity" | "Reshape" | "Flatten" | "Squeeze" | "Unsqueeze" => {
                match node.input.first().filter(|s| !s.is_empty()) {
                    Some(src) => Producer::View(src.clone()),
                    None => Producer::Other,
                }
            }
            "Concat" => {
                let parts: Option<Vec<(String, Vec<usize>)>> = node
                    .input
                    .iter()
                    .map(|n| self.shapes.get(n).map(|s| (n.clone(), s.clone())))
                    .collect();
                let Some(parts) = parts else { return Producer::Other };
                let rank = parts.first().map_or(0, |(_, s)| s.len());
                match axis_of(attr_i(node, "axis", 0), rank) {
                    Some(axis) => Producer::Concat { axis, parts },
                    None => Producer::Other,
                }
            }
            _ => Producer::Other,
        }
    }
}

/// Which of `items` the values `targets` depend on.
fn needed_items(items: &[Item], targets: &[String]) -> Vec<bool> {
    let mut producer: HashMap<&str, usize> = HashMap::new();
    for (i, item) in items.iter().enumerate() {
        for o in item.outputs() {
            producer.insert(o, i);
        }
    }
    let mut keep = vec![false; items.len()];
    let mut stack: Vec<&str> = targets.iter().map(String::as_str).collect();
    while let Some(v) = stack.pop() {
        if let Some(&i) = producer.get(v)
            && !keep[i]
        {
            keep[i] = true;
            stack.extend(items[i].inputs());
        }
    }
    keep
}

impl NativeEngine {
    /// Loads and plans `path` with every input fixed to its declared shape (or the one in
    /// `shapes`, by name, for inputs without a concrete declared shape). Every node is planned
    /// (an operator the engine does not support is refused here), and every output computed.
    pub fn load(path: &Path, shapes: &[(&str, &[usize])]) -> Result<NativeEngine, PolicyError> {
        let p = path.display().to_string();
        let proto = tract_onnx::onnx().proto_model_for_path(path).map_err(|e| model_err(&p, e))?;
        let model_dir = path.parent().map(|d| d.display().to_string());
        NativeEngine::from_proto(p, proto, model_dir, shapes)
    }

    /// [`NativeEngine::load`] of a parsed model; `p` names it in errors.
    fn from_proto(
        p: String,
        proto: pb::ModelProto,
        model_dir: Option<String>,
        shapes: &[(&str, &[usize])],
    ) -> Result<NativeEngine, PolicyError> {
        let opset = proto
            .opset_import
            .iter()
            .find(|o| o.domain.is_empty() || o.domain == "ai.onnx")
            .map_or(13, |o| o.version);
        let graph = proto.graph.ok_or_else(|| model_err(&p, "no graph"))?;
        let inputs = graph_inputs(&p, &graph, shapes)?;
        let outputs: Vec<String> = graph.output.iter().map(|o| o.name.clone()).collect();
        let mut producers = HashMap::new();
        for (i, n) in graph.node.iter().enumerate() {
            for o in n.output.iter().filter(|o| !o.is_empty()) {
                producers.insert(o.clone(), i);
            }
        }
        let mut source = Source {
            graph,
            opset,
            model_dir,
            producers,
            shapes: HashMap::new(),
            views: Vec::new(),
        };
        let Planned { plan, shapes, views } = source.plan(&p, &inputs, &outputs, Cover::Every)?;
        source.shapes = shapes;
        source.views = views;
        let output_lens = plan.target_slots.iter().map(|&s| plan.slots[s].len()).collect();
        Ok(NativeEngine { path: p, inputs, outputs, output_lens, source, plan })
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

    /// Number of values of model output `i`.
    pub fn output_len(&self, i: usize) -> usize {
        self.output_lens[i]
    }

    /// Plans only what `targets` need, each elements `range` (flattened) of model output
    /// `index`: the range is followed back through identities, reshapes and concatenations
    /// (`action[15..29]` of `Concat(lower 15, upper 14)` is `upper[0..14]`) and only the nodes
    /// the values it ends on depend on are planned; the rest of the model is not run. Returns
    /// for each target the plan value ([`NativeEngine::value`]) it is read from and its range
    /// there. An unknown output or an empty or out-of-range slice is an error naming it. The
    /// plan is the same steps as the plan of every node restricted to those the targets need,
    /// so a target has the same bits either way.
    pub fn prune(
        &mut self,
        targets: &[(usize, Range<usize>)],
    ) -> Result<Vec<(usize, Range<usize>)>, PolicyError> {
        let mut values: Vec<String> = Vec::new();
        let mut map = Vec::with_capacity(targets.len());
        for (o, range) in targets {
            let (name, len) = match (self.outputs.get(*o), self.output_lens.get(*o)) {
                (Some(n), Some(&l)) => (n, l),
                _ => return Err(model_err(&self.path, format!("the model has no output {o}"))),
            };
            if range.is_empty() || range.end > len {
                return Err(model_err(
                    &self.path,
                    format!(
                        "slice {}..{} of output `{name}` is empty or out of range (it has {len} \
                         values)",
                        range.start, range.end
                    ),
                ));
            }
            let (v, r) = resolve_slice(name.clone(), range.clone(), |v| self.source.producer(v));
            let k = values.iter().position(|x| *x == v).unwrap_or_else(|| {
                values.push(v);
                values.len() - 1
            });
            map.push((k, r));
        }
        if values != self.plan.targets {
            let cover = Cover::Needed(&self.source.views);
            self.plan = self.source.plan(&self.path, &self.inputs, &values, cover)?.plan;
        }
        Ok(map)
    }

    /// Whether the plan reads model input `i` (a step or a target reads its buffer).
    pub fn reads_input(&self, i: usize) -> bool {
        self.plan.reads.get(i).copied().unwrap_or(false)
    }

    /// Number of steps of the plan.
    pub fn step_count(&self) -> usize {
        self.plan.steps.len()
    }

    /// Writes model input `i`.
    pub fn set_input(&mut self, i: usize, values: &[f32]) -> Result<(), PolicyError> {
        let dst = &mut self.plan.slots[self.plan.input_slots[i]];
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
        let plan = &mut self.plan;
        for step in &plan.steps {
            let o = step.out();
            let mut out = std::mem::take(&mut plan.slots[o]);
            step.run(&plan.slots, &mut out);
            plan.slots[o] = out;
        }
    }

    /// Value `k` of the plan after the last run: after [`NativeEngine::load`] model output
    /// `k`, after [`NativeEngine::prune`] what it returned `k` for.
    pub fn value(&self, k: usize) -> &[f32] {
        &self.plan.slots[self.plan.target_slots[k]]
    }

    /// Mean time of each step over `runs` runs (inputs as set), slowest first.
    pub fn profile(&mut self, runs: usize) -> Vec<NodeTime> {
        let plan = &mut self.plan;
        let mut total = vec![0.0f64; plan.steps.len()];
        for _ in 0..runs {
            for (s, step) in plan.steps.iter().enumerate() {
                let t0 = std::time::Instant::now();
                let o = step.out();
                let mut out = std::mem::take(&mut plan.slots[o]);
                step.run(&plan.slots, &mut out);
                plan.slots[o] = out;
                total[s] += t0.elapsed().as_secs_f64();
            }
        }
        let mut rows: Vec<NodeTime> = plan
            .steps
            .iter()
            .zip(&plan.step_names)
            .zip(&total)
            .map(|((step, (name, op)), t)| NodeTime {
                op: step.kind().to_string(),
                detail: op.clone(),
                node: name.clone(),
                output: format!("{} values", plan.slots[step.out()].len()),
                micros: t / runs.max(1) as f64 * 1e6,
            })
            .collect();
        rows.sort_by(|a, b| b.micros.total_cmp(&a.micros));
        rows
    }
}

#[cfg(test)]
mod tests {
    use tract_onnx::pb::{
        AttributeProto, GraphProto, ModelProto, NodeProto, OperatorSetIdProto, TensorProto,
        TensorShapeProto, TypeProto, ValueInfoProto, tensor_shape_proto::Dimension,
    };

    use super::*;

    fn floats(name: &str, dims: &[i64], seed: f32) -> TensorProto {
        let n: i64 = dims.iter().product();
        TensorProto {
            name: name.into(),
            dims: dims.to_vec(),
            data_type: 1,
            // Values without a short binary expansion, so a changed rounding shows.
            float_data: (0..n).map(|i| ((i as f32 + seed) * 0.7311).sin() / 3.0).collect(),
            ..Default::default()
        }
    }

    fn ints(name: &str, data: &[i64]) -> TensorProto {
        TensorProto {
            name: name.into(),
            dims: vec![data.len() as i64],
            data_type: 7,
            int64_data: data.to_vec(),
            ..Default::default()
        }
    }

    fn node(op: &str, inputs: &[&str], output: &str) -> NodeProto {
        NodeProto {
            name: format!("/{output}"),
            op_type: op.into(),
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![output.into()],
            ..Default::default()
        }
    }

    fn concat(inputs: &[&str], output: &str, axis: i64) -> NodeProto {
        let axis = AttributeProto { name: "axis".into(), r#type: 2, i: axis, ..Default::default() };
        NodeProto { attribute: vec![axis], ..node("Concat", inputs, output) }
    }

    fn value(name: &str, dims: &[i64]) -> ValueInfoProto {
        let dim = dims
            .iter()
            .map(|&d| Dimension {
                value: Some(dimension::Value::DimValue(d)),
                ..Default::default()
            })
            .collect();
        let tensor = type_proto::Tensor { elem_type: 1, shape: Some(TensorShapeProto { dim }) };
        let r#type = Some(TypeProto {
            value: Some(type_proto::Value::TensorType(tensor)),
            ..Default::default()
        });
        ValueInfoProto { name: name.into(), r#type, ..Default::default() }
    }

    fn engine(
        nodes: Vec<NodeProto>,
        initializer: Vec<TensorProto>,
        inputs: &[(&str, &[i64])],
        output: (&str, &[i64]),
    ) -> NativeEngine {
        let graph = GraphProto {
            node: nodes,
            initializer,
            input: inputs.iter().map(|(n, d)| value(n, d)).collect(),
            output: vec![value(output.0, output.1)],
            ..Default::default()
        };
        let model = ModelProto {
            graph: Some(graph),
            opset_import: vec![OperatorSetIdProto { domain: String::new(), version: 13 }],
            ..Default::default()
        };
        NativeEngine::from_proto("test.onnx".into(), model, None, &[]).expect("plans")
    }

    /// Runs `e` on the inputs (model order) and returns each of `map`'s slices.
    fn run(
        e: &mut NativeEngine,
        inputs: &[Vec<f32>],
        map: &[(usize, Range<usize>)],
    ) -> Vec<Vec<f32>> {
        for (i, x) in inputs.iter().enumerate() {
            e.set_input(i, x).expect("input");
        }
        e.run();
        map.iter().map(|(k, r)| e.value(*k)[r.clone()].to_vec()).collect()
    }

    /// `y = Concat(Identity(Gemm(a) + d), Gemm(b))`, with a dead reshape of `Gemm(a)` planned
    /// before the Add: the plan of every node then counts one reader of `Gemm(a)` and folds
    /// `d` into its bias. A plan of `y[0..4]` leaves the reshape out, and must fold the same
    /// (a product then the Add would round differently).
    fn dead_view_model() -> NativeEngine {
        let nodes = vec![
            node("Gemm", &["a", "w1", "c1"], "x"),
            node("Reshape", &["x", "flat"], "unread"),
            node("Add", &["x", "d"], "r"),
            node("Gemm", &["b", "w2"], "z"),
            node("Identity", &["r"], "ri"),
            concat(&["ri", "z"], "y", 1),
        ];
        let inits = vec![
            floats("w1", &[4, 4], 1.0),
            floats("c1", &[4], 2.0),
            floats("d", &[4], 3.0),
            floats("w2", &[3, 2], 4.0),
            ints("flat", &[4]),
        ];
        engine(nodes, inits, &[("a", &[1, 4]), ("b", &[1, 3])], ("y", &[1, 6]))
    }

    #[test]
    fn a_slice_in_one_concatenated_part_plans_only_that_part_with_the_same_fusions() {
        let inputs = vec![vec![0.3, -1.7, 2.9, 0.45], vec![1.3, -0.2, 0.77]];
        let mut full = dead_view_model();
        // Gemm(a) with d in its bias, Gemm(b), the Concat.
        assert_eq!(full.step_count(), 3);
        let whole = run(&mut full, &inputs, &[(0, 0..6)]).remove(0);
        let mut e = dead_view_model();
        let map = e.prune(&[(0, 0..4)]).expect("prune");
        assert_eq!(map, [(0, 0..4)]);
        assert_eq!(e.step_count(), 1, "the Add was not folded into the product as at load");
        assert!(e.reads_input(0) && !e.reads_input(1));
        let part = run(&mut e, &inputs, &map).remove(0);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&part), bits(&whole[..4]));
        // The other part, shifted.
        let map = e.prune(&[(0, 4..6), (0, 5..6)]).expect("prune");
        assert_eq!(map, [(0, 0..2), (0, 1..2)]);
        assert!(!e.reads_input(0) && e.reads_input(1));
        assert_eq!(e.step_count(), 1);
        let parts = run(&mut e, &inputs, &map);
        assert_eq!(bits(&parts[0]), bits(&whole[4..]));
        assert_eq!(bits(&parts[1]), bits(&whole[5..]));
        // Across the parts: the whole concatenation, sliced.
        let map = e.prune(&[(0, 3..5)]).expect("prune");
        assert_eq!(map, [(0, 3..5)]);
        assert_eq!(e.step_count(), 3);
        assert!(e.reads_input(0) && e.reads_input(1));
        assert_eq!(bits(&run(&mut e, &inputs, &map)[0]), bits(&whole[3..5]));
        // Out of range, empty, unknown.
        for (o, r) in [(0, 4..7), (0, 2..2), (1, 0..1)] {
            let m = e.prune(&[(o, r.clone())]).expect_err("refused").to_string();
            assert!(m.contains("test.onnx") && (m.contains(&format!("{r:?}")) || o == 1), "{m}");
        }
    }

    #[test]
    fn a_slice_within_one_row_of_a_concatenation_on_a_middle_axis_is_followed() {
        // y [2, 5] = Concat(Relu(a) [2, 3], Neg(b) [2, 2], axis 1): row i is
        // [relu(a[i]) | -b[i]], so y[5..8] is relu(a)[3..6] and y[8..10] is -b[2..4].
        let nodes = vec![
            node("Relu", &["a"], "ra"),
            node("Flatten", &["b"], "fb"),
            node("Neg", &["fb"], "nb"),
            concat(&["ra", "nb"], "y", -1),
        ];
        let mut e = engine(nodes, vec![], &[("a", &[2, 3]), ("b", &[2, 2])], ("y", &[2, 5]));
        let inputs = vec![vec![1.0, -2.0, 3.0, -4.0, 5.0, 6.0], vec![7.0, 8.0, 9.0, 10.0]];
        let whole = run(&mut e, &inputs, &[(0, 0..10)]).remove(0);
        assert_eq!(whole, [1.0, 0.0, 3.0, -7.0, -8.0, 0.0, 5.0, 6.0, -9.0, -10.0]);
        let map = e.prune(&[(0, 5..8), (0, 8..10), (0, 9..10)]).expect("prune");
        assert_eq!(map, [(0, 3..6), (1, 2..4), (1, 3..4)]);
        assert_eq!(e.step_count(), 2);
        let parts = run(&mut e, &inputs, &map);
        assert_eq!(parts, [&whole[5..8], &whole[8..10], &whole[9..10]]);
        // Row 0's end and row 1's start: not one run of one part.
        let map = e.prune(&[(0, 4..6)]).expect("prune");
        assert_eq!(map, [(0, 4..6)]);
        assert_eq!(e.step_count(), 3);
        assert_eq!(run(&mut e, &inputs, &map)[0], whole[4..6]);
    }
}
