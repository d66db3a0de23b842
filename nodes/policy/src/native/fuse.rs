//! Decompositions recognized before planning, each run as one step with the same operations in
//! the same order as the nodes it replaces:
//!
//! - LayerNorm as torch exports it below opset 17: `ReduceMean(x, [-1])`, `Sub`, `Pow(., 2)`,
//!   `ReduceMean(., [-1])`, `Add(., eps)`, `Sqrt`, `Div`, then optionally `Mul` by a constant
//!   row and `Add` of a constant row.
//! - Exact GELU as torch exports it: `Div(x, c1)`, `Erf`, `Add(., c2)`, `Mul(x, .)`,
//!   `Mul(., c3)`.
//!
//! A pattern is taken only when each of its intermediate values has no other reader (and is not
//! a graph output), so removing those nodes changes nothing else.

use std::collections::HashMap;

use tract_onnx::pb;

/// What the planner plans, in graph order.
pub(super) enum Item<'g> {
    /// An ONNX node.
    Node(&'g pb::NodeProto),
    /// `out = (x * (erf(x / div) + add)) * mul`; `first` is the pattern's first node (names the
    /// step).
    Gelu { first: &'g pb::NodeProto, x: String, out: String, div: f32, add: f32, mul: f32 },
    /// `out` = rows of `x` normalized over the last axis, divided by their deviation, times the
    /// constant `g`, plus the constant `b`.
    LayerNorm {
        first: &'g pb::NodeProto,
        x: String,
        g: Option<String>,
        b: Option<String>,
        eps: f32,
        out: String,
    },
}

impl Item<'_> {
    /// The values the item reads.
    pub(super) fn inputs(&self) -> Vec<&str> {
        match self {
            Item::Node(n) => n.input.iter().filter(|i| !i.is_empty()).map(String::as_str).collect(),
            Item::Gelu { x, .. } => vec![x],
            Item::LayerNorm { x, g, b, .. } => {
                std::iter::once(x.as_str()).chain(g.as_deref()).chain(b.as_deref()).collect()
            }
        }
    }
}

impl Item<'_> {
    /// The values the item makes.
    pub(super) fn outputs(&self) -> Vec<&str> {
        match self {
            Item::Node(n) => {
                n.output.iter().filter(|o| !o.is_empty()).map(String::as_str).collect()
            }
            Item::Gelu { out, .. } | Item::LayerNorm { out, .. } => vec![out],
        }
    }
}

/// A constant's values and shape (integers as f32), if it is one the decoder reads.
type Decode<'d> = &'d dyn Fn(&pb::TensorProto) -> Option<(Vec<f32>, Vec<usize>)>;

/// The graph's nodes with every recognized pattern replaced by one item, placed where its last
/// node was (all its inputs are defined by then, and its readers come after).
pub(super) fn fuse<'g>(
    graph: &'g pb::GraphProto,
    outputs: &[String],
    decode: Decode,
) -> Vec<Item<'g>> {
    let nodes = &graph.node;
    let mut consts: HashMap<&str, &pb::TensorProto> =
        graph.initializer.iter().map(|t| (t.name.as_str(), t)).collect();
    for n in nodes.iter().filter(|n| n.op_type == "Constant" && is_onnx(n)) {
        if let (Some(o), Some(t)) = (
            n.output.first(),
            n.attribute.iter().find(|a| a.name == "value").and_then(|a| a.t.as_ref()),
        ) {
            consts.insert(o, t);
        }
    }
    let constant = |name: &str| consts.get(name).and_then(|t| decode(t));
    // A one-element constant of rank 0 or 1 (broadcasting it changes no shape).
    let scalar = |name: &str| {
        constant(name).filter(|(d, s)| d.len() == 1 && s.len() <= 1).map(|(d, _)| d[0])
    };
    let row = |name: &str| constant(name).is_some_and(|(_, s)| s.len() == 1);
    let mut readers: HashMap<&str, Vec<usize>> = HashMap::new();
    let mut producer: HashMap<&str, usize> = HashMap::new();
    for (i, n) in nodes.iter().enumerate() {
        for v in n.input.iter().filter(|v| !v.is_empty()) {
            readers.entry(v).or_default().push(i);
        }
        for v in &n.output {
            producer.insert(v, i);
        }
    }
    for o in outputs {
        readers.entry(o).or_default().push(usize::MAX);
    }
    // The only node reading `v` (none when a graph output or several nodes read it).
    let only = |v: &str| match readers.get(v).map(Vec::as_slice) {
        Some([r]) if *r != usize::MAX => Some(*r),
        _ => None,
    };
    let op = |i: usize, op: &str| nodes[i].op_type == op && is_onnx(&nodes[i]);
    let out0 = |i: usize| nodes[i].output.first().map(String::as_str).unwrap_or_default();

    let mut taken = vec![false; nodes.len()];
    let mut fused: HashMap<usize, Item<'g>> = HashMap::new();

    // GELU, from each Erf.
    for ie in (0..nodes.len()).filter(|&i| op(i, "Erf")) {
        let found = (|| {
            let t = nodes[ie].input.first()?;
            let id = *producer.get(t.as_str())?;
            if !op(id, "Div") || only(t) != Some(ie) {
                return None;
            }
            let x = nodes[id].input.first()?;
            let div = scalar(nodes[id].input.get(1)?)?;
            let ia = only(out0(ie)).filter(|&i| op(i, "Add"))?;
            let add = scalar(other(&nodes[ia], out0(ie))?)?;
            let im = only(out0(ia)).filter(|&i| op(i, "Mul"))?;
            if other(&nodes[im], out0(ia))? != x.as_str() {
                return None;
            }
            let im2 = only(out0(im)).filter(|&i| op(i, "Mul"))?;
            let mul = scalar(other(&nodes[im2], out0(im))?)?;
            let all = [id, ie, ia, im, im2];
            let item = Item::Gelu {
                first: &nodes[id],
                x: x.clone(),
                out: out0(im2).to_string(),
                div,
                add,
                mul,
            };
            Some((all.to_vec(), im2, item))
        })();
        if let Some((all, last, item)) = found
            && all.iter().all(|&i| !taken[i])
        {
            all.iter().for_each(|&i| taken[i] = true);
            fused.insert(last, item);
        }
    }

    // LayerNorm, from each ReduceMean over the last axis.
    let last_axis = |i: usize| {
        let n = &nodes[i];
        let keep = n.attribute.iter().find(|a| a.name == "keepdims").is_none_or(|a| a.i == 1);
        let axes: Option<Vec<f32>> = match n.attribute.iter().find(|a| a.name == "axes") {
            Some(a) => Some(a.ints.iter().map(|&v| v as f32).collect()),
            None => n.input.get(1).and_then(|v| constant(v)).map(|(d, _)| d),
        };
        keep && axes.as_deref() == Some(&[-1.0])
    };
    for ir in (0..nodes.len()).filter(|&i| op(i, "ReduceMean") && last_axis(i)) {
        let found = (|| {
            let x = nodes[ir].input.first()?;
            let is = only(out0(ir)).filter(|&i| op(i, "Sub"))?;
            if nodes[is].input != [x.clone(), out0(ir).to_string()] {
                return None;
            }
            let d = out0(is);
            let (ip, idiv) = match readers.get(d).map(Vec::as_slice)? {
                [a, b] if op(*a, "Pow") && op(*b, "Div") => (*a, *b),
                [a, b] if op(*b, "Pow") && op(*a, "Div") => (*b, *a),
                _ => return None,
            };
            if nodes[ip].input.first().map(String::as_str) != Some(d)
                || scalar(nodes[ip].input.get(1)?)? != 2.0
            {
                return None;
            }
            let ir2 = only(out0(ip)).filter(|&i| op(i, "ReduceMean") && last_axis(i))?;
            let ia = only(out0(ir2)).filter(|&i| op(i, "Add"))?;
            let eps = scalar(other(&nodes[ia], out0(ir2))?)?;
            let iq = only(out0(ia)).filter(|&i| op(i, "Sqrt"))?;
            if only(out0(iq)) != Some(idiv) || nodes[idiv].input != [d, out0(iq)] {
                return None;
            }
            let mut all = vec![ir, is, ip, ir2, ia, iq, idiv];
            let (mut g, mut b) = (None, None);
            if let Some(im) = only(out0(idiv)).filter(|&i| op(i, "Mul"))
                && let Some(gv) = other(&nodes[im], out0(idiv)).filter(|v| row(v))
            {
                g = Some(gv.to_string());
                all.push(im);
                if let Some(ib) = only(out0(im)).filter(|&i| op(i, "Add"))
                    && let Some(bv) = other(&nodes[ib], out0(im)).filter(|v| row(v))
                {
                    b = Some(bv.to_string());
                    all.push(ib);
                }
            }
            let last = *all.last()?;
            let item = Item::LayerNorm {
                first: &nodes[ir],
                x: x.clone(),
                g,
                b,
                eps,
                out: out0(last).into(),
            };
            Some((all, last, item))
        })();
        if let Some((all, last, item)) = found
            && all.iter().all(|&i| !taken[i])
        {
            all.iter().for_each(|&i| taken[i] = true);
            fused.insert(last, item);
        }
    }

    let mut items = Vec::with_capacity(nodes.len());
    for (i, n) in nodes.iter().enumerate() {
        if let Some(item) = fused.remove(&i) {
            items.push(item);
        } else if !taken[i] {
            items.push(Item::Node(n));
        }
    }
    items
}

fn is_onnx(n: &pb::NodeProto) -> bool {
    n.domain.is_empty() || n.domain == "ai.onnx"
}

/// For a two-input node reading `v`, its other input.
fn other<'n>(n: &'n pb::NodeProto, v: &str) -> Option<&'n str> {
    match n.input.as_slice() {
        [a, b] if a == v => Some(b),
        [a, b] if b == v => Some(a),
        _ => None,
    }
}
