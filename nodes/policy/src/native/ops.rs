//! Planning of the data-movement, shape and elementwise operators: each becomes a view, a copy
//! or gather table, an elementwise step, or (all inputs constant) a constant computed at load.

use tract_onnx::pb;

use super::{
    Act, BinOp, Planner, Step, Val, attr, attr_i, attr_ints, axis_of, broadcast, broadcast_table,
    err, gather_step, strides,
};
use crate::PolicyError;

/// ONNX data types (`TensorProto.DataType`).
const FLOAT: i64 = 1;
const INT32: i64 = 6;
const INT64: i64 = 7;
const BOOL: i64 = 9;
const DOUBLE: i64 = 11;

/// `table[i]` reads `in` of `in_len` elements at `i`: nothing moves.
fn is_identity(table: &[u32], in_len: usize) -> bool {
    table.len() == in_len && table.iter().enumerate().all(|(i, &t)| t as usize == i)
}

impl Planner<'_> {
    /// Output `name` of `node` is `out[i] = v[table[i]]` of shape `shape`: a view when nothing
    /// moves, a constant for a constant, else a copy or gather step.
    pub(super) fn select(
        &mut self,
        node: &pb::NodeProto,
        v: &Val,
        table: Vec<u32>,
        shape: Vec<usize>,
        name: &str,
    ) -> Result<(), PolicyError> {
        let src_len: usize = v.shape().iter().product();
        match v {
            Val::Const { data, .. } => {
                let data = table.iter().map(|&i| data[i as usize]).collect();
                self.vals.insert(name.to_string(), Val::Const { data, shape });
            }
            Val::Ints { data, .. } => {
                let data = table.iter().map(|&i| data[i as usize]).collect();
                self.vals.insert(name.to_string(), Val::Ints { data, shape });
            }
            Val::Slot { .. } if is_identity(&table, src_len) => {
                let src = node.input.first().cloned().unwrap_or_default();
                self.view(&src, name, v.clone().with_shape(shape));
            }
            Val::Slot { slot, .. } => {
                let src = node.input.first().cloned().unwrap_or_default();
                let (slot, table) = self.compose(&src, *slot, table);
                let out = self.new_slot(table.len());
                let step = gather_step(slot, table, out);
                self.push_as(node, &node.op_type.clone(), step, name, shape);
            }
        }
        Ok(())
    }

    /// `Constant`: a tensor, or one of the scalar/list forms.
    pub(super) fn constant(&self, node: &pb::NodeProto) -> Result<Val, PolicyError> {
        if let Some(t) = attr(node, "value").and_then(|a| a.t.as_ref()) {
            return self.load_tensor(t);
        }
        if let Some(a) = attr(node, "value_float") {
            return Ok(Val::Const { data: vec![a.f], shape: vec![] });
        }
        if let Some(a) = attr(node, "value_floats") {
            return Ok(Val::Const { data: a.floats.clone(), shape: vec![a.floats.len()] });
        }
        if let Some(a) = attr(node, "value_int") {
            return Ok(Val::Ints { data: vec![a.i], shape: vec![] });
        }
        if let Some(a) = attr(node, "value_ints") {
            return Ok(Val::Ints { data: a.ints.clone(), shape: vec![a.ints.len()] });
        }
        Err(err(self.path, node, "only tensor, float(s) and int(s) constants are supported"))
    }

    /// `Shape` (fixed shapes: a constant), with opset 15's `start` / `end`.
    pub(super) fn shape_of(&mut self, node: &pb::NodeProto) -> Result<(), PolicyError> {
        let shape = self.val(node, 0)?.shape().to_vec();
        let rank = shape.len() as i64;
        let at = |v: i64| (if v < 0 { v + rank } else { v }).clamp(0, rank) as usize;
        let start = at(attr_i(node, "start", 0));
        let end = at(attr_i(node, "end", rank));
        let data: Vec<i64> = shape[start..end.max(start)].iter().map(|&d| d as i64).collect();
        let v = Val::Ints { shape: vec![data.len()], data };
        self.vals.insert(node.output[0].clone(), v);
        Ok(())
    }

    /// `ConstantOfShape`: the shape must be constant.
    pub(super) fn constant_of_shape(&mut self, node: &pb::NodeProto) -> Result<(), PolicyError> {
        let dims = self.ints(node, 0)?;
        if dims.iter().any(|&d| d < 0) {
            return Err(err(self.path, node, format!("bad shape {dims:?}")));
        }
        let shape: Vec<usize> = dims.iter().map(|&d| d as usize).collect();
        let n = shape.iter().product();
        let value = match attr(node, "value").and_then(|a| a.t.as_ref()) {
            Some(t) => self.load_tensor(t)?,
            None => Val::Const { data: vec![0.0], shape: vec![1] },
        };
        let v = match value {
            Val::Const { data, .. } if data.len() == 1 => {
                Val::Const { data: vec![data[0]; n], shape }
            }
            Val::Ints { data, .. } if data.len() == 1 => {
                Val::Ints { data: vec![data[0]; n], shape }
            }
            _ => return Err(err(self.path, node, "`value` must hold one element")),
        };
        self.vals.insert(node.output[0].clone(), v);
        Ok(())
    }

    /// `Cast`: at run time only to float (a view: buffers are f32) or bool (0 or 1); constants
    /// to float, bool or integers.
    pub(super) fn cast(&mut self, node: &pb::NodeProto) -> Result<(), PolicyError> {
        let to = attr_i(node, "to", 0);
        let v = self.val(node, 0)?.clone();
        let out = node.output[0].clone();
        let nonzero = |d: &[f32]| d.iter().map(|&x| if x != 0.0 { 1.0 } else { 0.0 }).collect();
        let folded = match (v, to) {
            (v @ Val::Slot { .. }, FLOAT) => {
                let src = node.input[0].clone();
                self.view(&src, &out, v);
                return Ok(());
            }
            (Val::Slot { .. }, BOOL) => {
                let src = node.input[0].clone();
                return self.activation(node, "Cast", Act::NonZero, &src, &out);
            }
            (Val::Const { data, shape }, FLOAT | DOUBLE) => Val::Const { data, shape },
            (Val::Const { data, shape }, BOOL) => Val::Const { data: nonzero(&data), shape },
            (Val::Const { data, shape }, INT32 | INT64) => {
                Val::Ints { data: data.iter().map(|&x| x as i64).collect(), shape }
            }
            (Val::Ints { data, shape }, FLOAT | DOUBLE) => {
                Val::Const { data: data.iter().map(|&x| x as f32).collect(), shape }
            }
            (Val::Ints { data, shape }, BOOL) => Val::Const {
                data: data.iter().map(|&x| if x != 0 { 1.0 } else { 0.0 }).collect(),
                shape,
            },
            (v @ Val::Ints { .. }, INT32 | INT64) => v,
            _ => {
                return Err(err(
                    self.path,
                    node,
                    format!("Cast to data type {to} is not supported (run-time tensors are f32)"),
                ));
            }
        };
        self.vals.insert(out, folded);
        Ok(())
    }

    /// `Slice` with constant starts, ends, axes and steps (inputs from opset 10, attributes
    /// before).
    pub(super) fn slice(&mut self, node: &pb::NodeProto) -> Result<(), PolicyError> {
        let p = self.path;
        let v = self.val(node, 0)?.clone();
        let shape = v.shape().to_vec();
        let rank = shape.len();
        let (starts, ends, axes, steps) = if self.opset < 10 {
            let starts = attr_ints(node, "starts").unwrap_or_default();
            let ends = attr_ints(node, "ends").unwrap_or_default();
            let axes =
                attr_ints(node, "axes").unwrap_or_else(|| (0..starts.len() as i64).collect());
            let steps = vec![1; starts.len()];
            (starts, ends, axes, steps)
        } else {
            let starts = self.ints(node, 1)?;
            let ends = self.ints(node, 2)?;
            let axes =
                self.opt_ints(node, 3)?.unwrap_or_else(|| (0..starts.len() as i64).collect());
            let steps = self.opt_ints(node, 4)?.unwrap_or_else(|| vec![1; starts.len()]);
            (starts, ends, axes, steps)
        };
        if ends.len() != starts.len() || axes.len() != starts.len() || steps.len() != starts.len() {
            return Err(err(p, node, "starts, ends, axes and steps differ in length"));
        }
        // Per axis: first index, step, length.
        let mut ranges: Vec<(i64, i64, usize)> = shape.iter().map(|&d| (0, 1, d)).collect();
        for (((&s, &e), &a), &st) in starts.iter().zip(&ends).zip(&axes).zip(&steps) {
            let axis = axis_of(a, rank).ok_or_else(|| err(p, node, format!("bad axis {a}")))?;
            if st == 0 {
                return Err(err(p, node, "a step of 0"));
            }
            let dim = shape[axis] as i64;
            let wrap = |v: i64| if v < 0 { v.saturating_add(dim) } else { v };
            let (s, e) = (wrap(s), wrap(e));
            let len = if st > 0 {
                let (s, e) = (s.clamp(0, dim), e.clamp(0, dim));
                if e > s { (e - s + st - 1) / st } else { 0 }
            } else {
                let (s, e) = (s.clamp(0, dim - 1), e.clamp(-1, dim - 1));
                if s > e { (s - e - st - 1) / -st } else { 0 }
            };
            let first = if st > 0 { s.clamp(0, dim) } else { s.clamp(0, dim - 1) };
            ranges[axis] = (first, st, len as usize);
        }
        let out_shape: Vec<usize> = ranges.iter().map(|r| r.2).collect();
        if out_shape.contains(&0) {
            return Err(err(p, node, format!("the slice of {shape:?} is empty")));
        }
        let in_strides = strides(&shape);
        let out_strides = strides(&out_shape);
        let total: usize = out_shape.iter().product();
        let table = (0..total)
            .map(|i| {
                let mut src = 0i64;
                for d in 0..rank {
                    let c = (i / out_strides[d] % out_shape[d]) as i64;
                    src += (ranges[d].0 + c * ranges[d].1) * in_strides[d] as i64;
                }
                src as u32
            })
            .collect();
        self.select(node, &v, table, out_shape, &node.output[0].clone())
    }

    /// `Gather` with constant indices (negative ones count from the end).
    pub(super) fn gather(&mut self, node: &pb::NodeProto) -> Result<(), PolicyError> {
        let p = self.path;
        let v = self.val(node, 0)?.clone();
        let shape = v.shape().to_vec();
        let (idx, ishape) = match self.val(node, 1)? {
            Val::Ints { data, shape } => (data.clone(), shape.clone()),
            _ => return Err(err(p, node, "the indices must be constant")),
        };
        let axis = axis_of(attr_i(node, "axis", 0), shape.len())
            .ok_or_else(|| err(p, node, "bad axis"))?;
        let dim = shape[axis];
        let idx: Vec<usize> = idx
            .iter()
            .map(|&i| {
                let j = if i < 0 { i + dim as i64 } else { i };
                usize::try_from(j)
                    .ok()
                    .filter(|&j| j < dim)
                    .ok_or_else(|| err(p, node, format!("index {i} out of range for {dim}")))
            })
            .collect::<Result<_, _>>()?;
        let outer: usize = shape[..axis].iter().product();
        let inner: usize = shape[axis + 1..].iter().product();
        let mut table = Vec::with_capacity(outer * idx.len() * inner);
        for o in 0..outer {
            for &i in &idx {
                table.extend((0..inner).map(|j| ((o * dim + i) * inner + j) as u32));
            }
        }
        let out_shape: Vec<usize> =
            shape[..axis].iter().chain(&ishape).chain(&shape[axis + 1..]).copied().collect();
        self.select(node, &v, table, out_shape, &node.output[0].clone())
    }

    /// `Split` into constant sizes (the `split` input from opset 13, the attribute before,
    /// else equal parts; opset 18's `num_outputs` makes the last part the smaller).
    pub(super) fn split(&mut self, node: &pb::NodeProto) -> Result<(), PolicyError> {
        let p = self.path;
        let v = self.val(node, 0)?.clone();
        let shape = v.shape().to_vec();
        let axis = axis_of(attr_i(node, "axis", 0), shape.len())
            .ok_or_else(|| err(p, node, "bad axis"))?;
        let dim = shape[axis];
        let parts = node.output.len();
        let sizes: Vec<usize> = match attr_ints(node, "split") {
            Some(s) if self.opset < 13 => s.iter().map(|&v| v.max(0) as usize).collect(),
            _ => match self.opt_ints(node, 1)? {
                Some(s) => s.iter().map(|&v| v.max(0) as usize).collect(),
                None => {
                    let chunk = dim.div_ceil(parts.max(1));
                    (0..parts).map(|k| chunk.min(dim.saturating_sub(k * chunk))).collect()
                }
            },
        };
        if sizes.len() != parts || sizes.iter().sum::<usize>() != dim || sizes.contains(&0) {
            return Err(err(p, node, format!("cannot split {dim} into {sizes:?}")));
        }
        let outer: usize = shape[..axis].iter().product();
        let inner: usize = shape[axis + 1..].iter().product();
        let mut start = 0;
        for (k, &size) in sizes.iter().enumerate() {
            let name = node.output[k].clone();
            if !name.is_empty() && self.uses.contains_key(&name) {
                let mut table = Vec::with_capacity(outer * size * inner);
                for o in 0..outer {
                    let from = (o * dim + start) * inner;
                    table.extend((from..from + size * inner).map(|i| i as u32));
                }
                let mut out_shape = shape.clone();
                out_shape[axis] = size;
                self.select(node, &v, table, out_shape, &name)?;
            }
            start += size;
        }
        Ok(())
    }

    /// `Expand` to a constant shape (numpy broadcasting both ways).
    pub(super) fn expand(&mut self, node: &pb::NodeProto) -> Result<(), PolicyError> {
        let v = self.val(node, 0)?.clone();
        let want = self.ints(node, 1)?;
        if want.iter().any(|&d| d < 1) {
            return Err(err(self.path, node, format!("bad shape {want:?}")));
        }
        let want: Vec<usize> = want.iter().map(|&d| d as usize).collect();
        let shape = broadcast(v.shape(), &want).ok_or_else(|| {
            err(self.path, node, format!("cannot expand {:?} to {want:?}", v.shape()))
        })?;
        let table = broadcast_table(v.shape(), &shape);
        self.select(node, &v, table, shape, &node.output[0].clone())
    }

    /// `Where(c, a, b)` with broadcasting.
    pub(super) fn where_(&mut self, node: &pb::NodeProto) -> Result<(), PolicyError> {
        let p = self.path;
        let vals: Vec<Val> =
            (0..3).map(|i| self.val(node, i).cloned()).collect::<Result<_, _>>()?;
        let shape = broadcast(vals[0].shape(), vals[1].shape())
            .and_then(|s| broadcast(&s, vals[2].shape()))
            .ok_or_else(|| err(p, node, "the inputs do not broadcast"))?;
        let tables: Vec<Vec<u32>> =
            vals.iter().map(|v| broadcast_table(v.shape(), &shape)).collect();
        let out = node.output[0].clone();
        if vals.iter().all(Val::is_const) {
            let cond: Vec<bool> = match &vals[0] {
                Val::Const { data, .. } => {
                    tables[0].iter().map(|&i| data[i as usize] != 0.0).collect()
                }
                Val::Ints { data, .. } => {
                    tables[0].iter().map(|&i| data[i as usize] != 0).collect()
                }
                Val::Slot { .. } => return Err(err(p, node, "not a constant")),
            };
            let pick = |k: usize| if cond[k] { (1, tables[1][k]) } else { (2, tables[2][k]) };
            let v = match (&vals[1], &vals[2]) {
                (Val::Ints { data: a, .. }, Val::Ints { data: b, .. }) => {
                    let data = (0..cond.len())
                        .map(|k| match pick(k) {
                            (1, i) => a[i as usize],
                            (_, i) => b[i as usize],
                        })
                        .collect();
                    Val::Ints { data, shape }
                }
                (Val::Const { data: a, .. }, Val::Const { data: b, .. }) => {
                    let data = (0..cond.len())
                        .map(|k| match pick(k) {
                            (1, i) => a[i as usize],
                            (_, i) => b[i as usize],
                        })
                        .collect();
                    Val::Const { data, shape }
                }
                _ => return Err(err(p, node, "the two branches differ in type")),
            };
            self.vals.insert(out, v);
            return Ok(());
        }
        let mut slots = [0; 3];
        let mut idx: [Option<Vec<u32>>; 3] = [None, None, None];
        for (k, t) in tables.into_iter().enumerate() {
            let (s, sh) = self.slot(node, k)?;
            slots[k] = s;
            idx[k] = (sh != shape).then_some(t);
        }
        let o = self.new_slot(shape.iter().product());
        let step = Step::Where { c: slots[0], a: slots[1], b: slots[2], idx, out: o };
        self.push(node, step, shape);
        Ok(())
    }

    /// The elementwise binary operators (arithmetic, `Pow`, comparisons), broadcasting.
    pub(super) fn binary(&mut self, node: &pb::NodeProto, op: BinOp) -> Result<(), PolicyError> {
        let p = self.path;
        let (a, mut b) = (self.val(node, 0)?.clone(), self.val(node, 1)?.clone());
        let mut b_name = node.input[1].clone();
        // An integer exponent (Pow's T2 may be an integer type) as f32.
        if let (BinOp::Pow, false, Val::Ints { data, shape }) = (op, a.is_const(), &b) {
            b = Val::Const { data: data.iter().map(|&v| v as f32).collect(), shape: shape.clone() };
            b_name.push_str("#f32");
            self.vals.insert(b_name.clone(), b.clone());
        }
        let shape = broadcast(a.shape(), b.shape()).ok_or_else(|| {
            err(p, node, format!("cannot broadcast {:?} and {:?}", a.shape(), b.shape()))
        })?;
        let out = node.output[0].clone();
        if a.is_const() && b.is_const() {
            let v = fold_binary(op, &a, &b, &shape)
                .ok_or_else(|| err(p, node, "integer overflow or division by zero"))?;
            self.vals.insert(out, v);
            return Ok(());
        }
        // x^2 as x * x (what onnxruntime and tract do too), fusable into a product.
        if op == BinOp::Pow
            && let Val::Const { data, .. } = &b
            && data.len() == 1
            && data[0] == 2.0
            && a.shape() == shape.as_slice()
        {
            let src = node.input[0].clone();
            return self.activation(node, "Pow", Act::Square, &src, &out);
        }
        // A constant scalar on either side.
        for (ci, xi, left) in [(1, 0, false), (0, 1, true)] {
            let (c, x) = if ci == 1 { (&b, &a) } else { (&a, &b) };
            if let Val::Const { data, .. } = c
                && data.len() == 1
                && x.shape() == shape.as_slice()
            {
                let c = data[0];
                let (xs, _) = self.slot(node, xi)?;
                let o = self.new_slot(shape.iter().product());
                self.push(node, Step::Scalar { op, x: xs, c, left, out: o }, shape);
                return Ok(());
            }
        }
        let (sa, ashape) = self.slot(node, 0)?;
        let (sb, bshape) = self.slot_of(node, &b_name)?;
        let a_idx = (ashape != shape).then(|| broadcast_table(&ashape, &shape));
        let b_idx = (bshape != shape).then(|| broadcast_table(&bshape, &shape));
        let o = self.new_slot(shape.iter().product());
        self.push(node, Step::Binary { op, a: sa, b: sb, a_idx, b_idx, out: o }, shape);
        Ok(())
    }

    /// `Concat` of constants only, computed now (shape arithmetic); None when a part is a
    /// run-time value.
    pub(super) fn fold_concat(
        &self,
        node: &pb::NodeProto,
        blocks: &[usize],
        outer: usize,
        shape: &[usize],
    ) -> Result<Option<Val>, PolicyError> {
        let vals: Vec<&Val> =
            (0..blocks.len()).map(|i| self.val(node, i)).collect::<Result<_, _>>()?;
        if !vals.iter().all(|v| v.is_const()) {
            return Ok(None);
        }
        let shape = shape.to_vec();
        if vals.iter().all(|v| matches!(v, Val::Ints { .. })) {
            let mut data = Vec::new();
            for o in 0..outer {
                for (v, &b) in vals.iter().zip(blocks) {
                    if let Val::Ints { data: d, .. } = v {
                        data.extend_from_slice(&d[o * b..(o + 1) * b]);
                    }
                }
            }
            return Ok(Some(Val::Ints { data, shape }));
        }
        if vals.iter().all(|v| matches!(v, Val::Const { .. })) {
            let mut data = Vec::new();
            for o in 0..outer {
                for (v, &b) in vals.iter().zip(blocks) {
                    if let Val::Const { data: d, .. } = v {
                        data.extend_from_slice(&d[o * b..(o + 1) * b]);
                    }
                }
            }
            return Ok(Some(Val::Const { data, shape }));
        }
        Err(err(self.path, node, "integer and float inputs mixed"))
    }
}

/// `op(a, b)` of two constants, broadcast to `shape` (integers stay integers; comparisons give
/// 0 or 1); None on integer overflow or division by zero.
fn fold_binary(op: BinOp, a: &Val, b: &Val, shape: &[usize]) -> Option<Val> {
    let (ta, tb) = (broadcast_table(a.shape(), shape), broadcast_table(b.shape(), shape));
    let shape = shape.to_vec();
    let f = |v: &Val, i: u32| match v {
        Val::Const { data, .. } => data[i as usize],
        Val::Ints { data, .. } => data[i as usize] as f32,
        Val::Slot { .. } => f32::NAN,
    };
    if let (Val::Ints { data: da, .. }, Val::Ints { data: db, .. }) = (a, b) {
        let data: Vec<i64> = ta
            .iter()
            .zip(&tb)
            .map(|(&i, &j)| op.apply_int(da[i as usize], db[j as usize]))
            .collect::<Option<_>>()?;
        return Some(if op.is_comparison() {
            Val::Const { data: data.iter().map(|&v| v as f32).collect(), shape }
        } else {
            Val::Ints { data, shape }
        });
    }
    let data = ta.iter().zip(&tb).map(|(&i, &j)| op.apply(f(a, i), f(b, j))).collect();
    Some(Val::Const { data, shape })
}
