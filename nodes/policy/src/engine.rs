//! Inference: the model is loaded, checked against the policy's inputs (names, shapes) and
//! planned once with fixed shapes, on one of two engines ([`EngineKind`]):
//!
//! - `tract` (default): tract-onnx, typed and optimized once; each step writes the inputs into
//!   tensors it keeps and runs one kept plan state. Runs any model tract reads.
//! - `native`: [`crate::native`], this crate's own fixed-shape executor for MLP, CNN and
//!   transformer policies (no allocation per step, weights packed at load, bit-identical across
//!   CPUs).
//! - `auto`: native when the model loads on it, else tract; the choice and the reason are
//!   logged.
//!
//! Binding ([`Engine::bind`], [`Engine::bind_slices`]) fixes the order of the inputs and outputs
//! and prunes the plan: only what the bound outputs depend on is planned and run. A bound output
//! may be a slice of a model output (e.g. `action[15..29]`): the slice is followed back through
//! the nodes that only move it whole (`resolve_slice`: identities, reshapes, a concatenation
//! one of whose parts holds the whole slice), and the plan computes the tensor it ends on (the
//! upper-body head of RPL's student, not its lower-body transformer). Where it cannot be
//! followed exactly, the slice is copied out of the full tensor. An input the pruned plan does
//! not read need not be bound.

use std::{ops::Range, path::Path};

use serde::Deserialize;
use tract_onnx::{
    prelude::*,
    tract_core::ops::{array::TypedConcat, change_axes::AxisOp, identity::Identity},
    tract_hir::infer::Factoid,
};

pub use crate::model::NodeTime;
use crate::{
    PolicyError,
    model::{Producer, input_shape, model_err, resolve_slice},
    native::NativeEngine,
};

/// Which engine runs a model.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EngineKind {
    /// tract-onnx: every operator tract supports (recurrent models included).
    #[default]
    Tract,
    /// The native executor: the operators of MLP, CNN and transformer policies, refused at
    /// load otherwise.
    Native,
    /// Native when the model loads on it, else tract (the choice and the reason are logged at
    /// `info`). A loaded [`Engine`] reports the engine it chose.
    Auto,
}

/// A loaded, planned ONNX model.
pub struct Engine {
    path: String,
    backend: Backend,
    /// For each bound input (caller order), its model input index.
    input_map: Vec<usize>,
    /// For each bound output (caller order): the plan's value it is read from and the elements
    /// of that value (flattened) it is.
    output_map: Vec<(usize, Range<usize>)>,
    /// For each bound output, how errors name it (`action`, `action[15..29]`).
    output_labels: Vec<String>,
}

enum Backend {
    Tract(TractPlan),
    Native(NativeEngine),
}

struct TractPlan {
    inputs: Vec<(String, Vec<usize>)>,
    outputs: Vec<String>,
    /// Number of values of each model output.
    output_lens: Vec<usize>,
    /// The typed model before optimization, with the file's outputs: what each binding plans
    /// from.
    typed: TypedModel,
    /// The outlets of `typed` the current plan computes (its outputs, in order).
    outlets: Vec<OutletId>,
    /// Number of values of each of the plan's outputs.
    lens: Vec<usize>,
    /// For each model input, whether the current plan reads it.
    reads: Vec<bool>,
    state: Option<TypedSimpleState>,
    /// Input tensors in model order, written in place each step (an input the plan does not
    /// read keeps zeros).
    tensors: Vec<Arc<Tensor>>,
}

/// `name[start..end]`, or `name` for the whole of an output of `len`.
fn label(name: &str, range: &Range<usize>, len: usize) -> String {
    if *range == (0..len) {
        name.to_string()
    } else {
        format!("{name}[{}..{}]", range.start, range.end)
    }
}

impl Engine {
    /// Loads `path` on tract with every input fixed to its declared f32 shape. An input without
    /// a concrete declared shape takes the one in `shapes` (by name).
    pub fn load(path: &Path, shapes: &[(&str, &[usize])]) -> Result<Engine, PolicyError> {
        Engine::load_on(EngineKind::Tract, path, shapes)
    }

    /// Loads `path` on the engine `kind` (shapes as in [`Engine::load`]).
    pub fn load_on(
        kind: EngineKind,
        path: &Path,
        shapes: &[(&str, &[usize])],
    ) -> Result<Engine, PolicyError> {
        let backend = match kind {
            EngineKind::Tract => Backend::Tract(TractPlan::load(path, shapes)?),
            EngineKind::Native => Backend::Native(NativeEngine::load(path, shapes)?),
            EngineKind::Auto => match NativeEngine::load(path, shapes) {
                Ok(n) => {
                    tracing::info!(
                        model = %path.display(),
                        "engine auto: native (every operator is supported)"
                    );
                    Backend::Native(n)
                }
                Err(e) => {
                    tracing::info!(model = %path.display(), "engine auto: tract, because {e}");
                    Backend::Tract(TractPlan::load(path, shapes)?)
                }
            },
        };
        Ok(Engine {
            path: path.display().to_string(),
            backend,
            input_map: Vec::new(),
            output_map: Vec::new(),
            output_labels: Vec::new(),
        })
    }

    /// The engine running the model (never [`EngineKind::Auto`]: the one it chose).
    pub fn kind(&self) -> EngineKind {
        match self.backend {
            Backend::Tract(_) => EngineKind::Tract,
            Backend::Native(_) => EngineKind::Native,
        }
    }
}

impl TractPlan {
    fn load(path: &Path, shapes: &[(&str, &[usize])]) -> Result<TractPlan, PolicyError> {
        let p = path.display().to_string();
        let mut model = tract_onnx::onnx().model_for_path(path).map_err(|e| model_err(&p, e))?;
        let mut inputs = Vec::new();
        for (ix, outlet) in
            model.input_outlets().map_err(|e| model_err(&p, e))?.to_vec().iter().enumerate()
        {
            let name = model.node(outlet.node).name.clone();
            let fact = model.input_fact(ix).map_err(|e| model_err(&p, e))?;
            if let Some(dt) = fact.datum_type.concretize()
                && dt != f32::datum_type()
            {
                return Err(PolicyError::Model(format!("{p}: input `{name}` is {dt:?}, not f32")));
            }
            let declared = fact.shape.as_concrete_finite().ok().flatten().map(|s| s.to_vec());
            let shape = input_shape(&p, &name, declared, shapes)?;
            model
                .set_input_fact(ix, InferenceFact::dt_shape(f32::datum_type(), shape.clone()))
                .map_err(|e| model_err(&p, e))?;
            inputs.push((name, shape));
        }
        let outputs = model
            .output_outlets()
            .map_err(|e| model_err(&p, e))?
            .iter()
            .map(|o| {
                model
                    .outlet_label(*o)
                    .map(str::to_string)
                    .unwrap_or_else(|| model.node(o.node).name.clone())
            })
            .collect();
        let typed = model.into_typed().map_err(|e| model_err(&p, e))?;
        let tensors = inputs
            .iter()
            .map(|(_, s)| Tensor::zero::<f32>(s).map(Arc::new))
            .collect::<TractResult<Vec<_>>>()
            .map_err(|e| model_err(&p, e))?;
        let mut plan = TractPlan {
            inputs,
            outputs,
            output_lens: Vec::new(),
            typed,
            outlets: Vec::new(),
            lens: Vec::new(),
            reads: Vec::new(),
            state: None,
            tensors,
        };
        let all = plan.typed.output_outlets().map_err(|e| model_err(&p, e))?.to_vec();
        plan.replan(&p, all)?;
        plan.output_lens = plan.lens.clone();
        Ok(plan)
    }

    /// Plans the outlets `outlets` of the typed model (the plan's outputs, in order): tract's
    /// optimizer drops every node they do not depend on.
    fn replan(&mut self, path: &str, outlets: Vec<OutletId>) -> Result<(), PolicyError> {
        let e = |e| model_err(path, e);
        let runnable = self
            .typed
            .clone()
            .with_output_outlets(&outlets)
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .map_err(e)?;
        let model = runnable.model();
        let mut lens = Vec::with_capacity(outlets.len());
        for (k, o) in model.output_outlets().map_err(e)?.iter().enumerate() {
            let fact = model.outlet_fact(*o).map_err(e)?;
            let len = fact.shape.as_concrete().map(|s| s.iter().product::<usize>());
            lens.push(len.ok_or_else(|| {
                model_err(path, format!("plan output {k} has no fixed shape ({fact:?})"))
            })?);
        }
        let ins = model.input_outlets().map_err(e)?;
        let outs = model.output_outlets().map_err(e)?;
        let reads = ins
            .iter()
            .map(|i| !model.outlet_successors(*i).is_empty() || outs.contains(i))
            .collect();
        let state = runnable.spawn().map_err(e)?;
        for t in &mut self.tensors {
            let zero = Tensor::zero::<f32>(t.shape()).map_err(e)?;
            *t = Arc::new(zero);
        }
        self.state = Some(state);
        self.outlets = outlets;
        self.lens = lens;
        self.reads = reads;
        Ok(())
    }

    /// How the typed model makes the value at `o`, for [`resolve_slice`].
    fn producer(&self, o: &OutletId) -> Producer<OutletId> {
        let node = self.typed.node(o.node);
        let Some(&src) = node.inputs.first() else { return Producer::Other };
        if o.slot != 0 {
            return Producer::Other;
        }
        if let Some(c) = node.op_as::<TypedConcat>() {
            let mut parts = Vec::with_capacity(node.inputs.len());
            for i in &node.inputs {
                let shape = self.typed.outlet_fact(*i).ok().and_then(|f| f.shape.as_concrete());
                let Some(shape) = shape else { return Producer::Other };
                parts.push((*i, shape.to_vec()));
            }
            return Producer::Concat { axis: c.axis, parts };
        }
        match node.op_as::<AxisOp>() {
            // Adding or removing a unit axis, or a reshape, keeps the flattened order.
            Some(AxisOp::Add(_) | AxisOp::Rm(_) | AxisOp::Reshape(..)) => Producer::View(src),
            Some(AxisOp::Move(..)) => Producer::Other,
            None if node.op_is::<Identity>() => Producer::View(src),
            None => Producer::Other,
        }
    }

    /// Plans `targets` (model output, elements); returns for each the plan output it is read
    /// from and its elements there.
    fn prune(
        &mut self,
        path: &str,
        targets: &[(usize, Range<usize>)],
    ) -> Result<Vec<(usize, Range<usize>)>, PolicyError> {
        let outputs = self.typed.output_outlets().map_err(|e| model_err(path, e))?.to_vec();
        let mut outlets: Vec<OutletId> = Vec::new();
        let mut map = Vec::with_capacity(targets.len());
        for (o, range) in targets {
            let (outlet, r) = resolve_slice(outputs[*o], range.clone(), |v| self.producer(v));
            let k = outlets.iter().position(|x| *x == outlet).unwrap_or_else(|| {
                outlets.push(outlet);
                outlets.len() - 1
            });
            map.push((k, r));
        }
        if outlets != self.outlets {
            self.replan(path, outlets)?;
        }
        Ok(map)
    }
}

impl Engine {
    /// The model's inputs: name and shape.
    pub fn inputs(&self) -> &[(String, Vec<usize>)] {
        match &self.backend {
            Backend::Tract(t) => &t.inputs,
            Backend::Native(n) => n.inputs(),
        }
    }

    /// The model's output names.
    pub fn outputs(&self) -> &[String] {
        match &self.backend {
            Backend::Tract(t) => &t.outputs,
            Backend::Native(n) => n.outputs(),
        }
    }

    /// Number of values of each model output (flattened), in [`Engine::outputs`] order.
    pub fn output_lens(&self) -> Vec<usize> {
        match &self.backend {
            Backend::Tract(t) => t.output_lens.clone(),
            Backend::Native(n) => (0..n.outputs().len()).map(|i| n.output_len(i)).collect(),
        }
    }

    /// Fixes the order in which [`Engine::run`] takes inputs and returns outputs, whole model
    /// outputs here: every model input must be named exactly once, even one the outputs do not
    /// depend on (a policy that feeds a model feeds all of it); only the nodes the outputs
    /// depend on are planned. Returns one zeroed buffer per output.
    pub fn bind(
        &mut self,
        inputs: &[&str],
        outputs: &[String],
    ) -> Result<Vec<Vec<f32>>, PolicyError> {
        let whole: Vec<(&str, Option<Range<usize>>)> =
            outputs.iter().map(|o| (o.as_str(), None)).collect();
        self.bind_with(inputs, &whole, true)
    }

    /// Fixes the order in which [`Engine::run`] takes inputs and returns outputs, and plans only
    /// what those outputs need.
    ///
    /// Each output is a model output by name, whole (`None`) or elements `start..end` of it
    /// flattened (batch 1: `action[15..29]` is `("action", Some(15..29))`); its buffer has
    /// that many values. A slice is followed back through identities, reshapes and a
    /// concatenation one of whose parts holds all of it, and the plan computes only that part
    /// (RPL's `action[15..29]`: the upper-body MLP); a slice that cannot be followed exactly
    /// (one across two parts of a concatenation) is copied out of the whole tensor, which is
    /// then computed. Every model input the plan reads must be named, once; an input it does
    /// not read may be left out (tract is fed a kept zero tensor for it). An unknown or repeated input, an
    /// unknown output, an empty or out-of-range slice and an unnamed input the plan reads are
    /// errors naming it; after an error the engine is unbound ([`Engine::run`] refuses).
    /// Returns one zeroed buffer per output, after a trial run on zeros.
    pub fn bind_slices(
        &mut self,
        inputs: &[&str],
        outputs: &[(&str, Option<Range<usize>>)],
    ) -> Result<Vec<Vec<f32>>, PolicyError> {
        self.bind_with(inputs, outputs, false)
    }

    /// [`Engine::bind_slices`]; with `all_inputs` every model input must be named, as
    /// [`Engine::bind`] wants.
    fn bind_with(
        &mut self,
        inputs: &[&str],
        outputs: &[(&str, Option<Range<usize>>)],
        all_inputs: bool,
    ) -> Result<Vec<Vec<f32>>, PolicyError> {
        self.input_map.clear();
        self.output_map.clear();
        self.output_labels.clear();
        let model_inputs = self.inputs();
        let mut input_map = Vec::new();
        for name in inputs {
            let ix = model_inputs.iter().position(|(n, _)| n == name).ok_or_else(|| {
                PolicyError::Model(format!(
                    "{}: the model has no input `{name}` (it has {:?})",
                    self.path,
                    model_inputs.iter().map(|(n, _)| n).collect::<Vec<_>>()
                ))
            })?;
            if input_map.contains(&ix) {
                return Err(PolicyError::Model(format!(
                    "{}: input `{name}` is bound twice",
                    self.path
                )));
            }
            input_map.push(ix);
        }
        if all_inputs
            && let Some((name, _)) = model_inputs
                .iter()
                .enumerate()
                .find(|(i, _)| !input_map.contains(i))
                .map(|(_, x)| x)
        {
            return Err(PolicyError::Model(format!(
                "{}: model input `{name}` is not fed by the policy",
                self.path
            )));
        }
        let lens = self.output_lens();
        let mut targets = Vec::with_capacity(outputs.len());
        let mut labels = Vec::with_capacity(outputs.len());
        for (name, range) in outputs {
            let o = self.outputs().iter().position(|n| n == name).ok_or_else(|| {
                PolicyError::Model(format!(
                    "{}: the model has no output `{name}` (it has {:?})",
                    self.path,
                    self.outputs()
                ))
            })?;
            let range = range.clone().unwrap_or(0..lens[o]);
            if range.is_empty() || range.end > lens[o] {
                return Err(PolicyError::Model(format!(
                    "{}: slice {}..{} of output `{name}` is empty or out of range (it has {} \
                     values)",
                    self.path, range.start, range.end, lens[o]
                )));
            }
            labels.push(label(name, &range, lens[o]));
            targets.push((o, range));
        }
        let output_map = match &mut self.backend {
            Backend::Tract(t) => t.prune(&self.path, &targets)?,
            Backend::Native(n) => n.prune(&targets)?,
        };
        let model_inputs = self.inputs();
        for (i, (name, _)) in model_inputs.iter().enumerate() {
            if !input_map.contains(&i) && self.reads_input_ix(i) {
                return Err(PolicyError::Model(format!(
                    "{}: model input `{name}` is not fed by the policy (the plan for {} reads it)",
                    self.path,
                    labels.join(", ")
                )));
            }
        }
        let zeros: Vec<Vec<f32>> =
            input_map.iter().map(|&i| vec![0.0; model_inputs[i].1.iter().product()]).collect();
        let mut out: Vec<Vec<f32>> = output_map.iter().map(|(_, r)| vec![0.0; r.len()]).collect();
        self.input_map = input_map;
        self.output_map = output_map;
        self.output_labels = labels;
        let slices: Vec<&[f32]> = zeros.iter().map(Vec::as_slice).collect();
        if let Err(e) = self.run(&slices, &mut out) {
            self.input_map.clear();
            self.output_map.clear();
            self.output_labels.clear();
            return Err(e);
        }
        for o in &mut out {
            o.fill(0.0);
        }
        Ok(out)
    }

    /// Whether the bound plan reads model input `name` (false for an unknown name). Before
    /// the first bind: the plan of every output.
    pub fn reads_input(&self, name: &str) -> bool {
        self.inputs().iter().position(|(n, _)| n == name).is_some_and(|i| self.reads_input_ix(i))
    }

    fn reads_input_ix(&self, i: usize) -> bool {
        match &self.backend {
            Backend::Tract(t) => t.reads.get(i).copied().unwrap_or(false),
            Backend::Native(n) => n.reads_input(i),
        }
    }

    /// The size of the bound plan (before the first bind: the plan of every output): the
    /// native engine's steps, or the nodes tract evaluates (its optimized plan's order, inputs
    /// included, constants not).
    pub fn plan_size(&self) -> usize {
        match &self.backend {
            Backend::Tract(t) => {
                t.state.as_ref().map_or(0, |s| s.plan().order_without_consts().len())
            }
            Backend::Native(n) => n.step_count(),
        }
    }

    /// Runs one step: `inputs` in bind order, outputs copied into `outputs` (bind order, each
    /// of the size [`Engine::bind_slices`] returned).
    pub fn run(&mut self, inputs: &[&[f32]], outputs: &mut [Vec<f32>]) -> Result<(), PolicyError> {
        if inputs.len() != self.input_map.len() || outputs.len() != self.output_map.len() {
            return Err(PolicyError::BadInput(format!(
                "{}: {} inputs and {} outputs for {} bound inputs and {} bound outputs",
                self.path,
                inputs.len(),
                outputs.len(),
                self.input_map.len(),
                self.output_map.len()
            )));
        }
        fn copy(path: &str, name: &str, src: &[f32], dst: &mut [f32]) -> Result<(), PolicyError> {
            if src.len() != dst.len() {
                return Err(PolicyError::BadInput(format!(
                    "{path}: the buffer of output `{name}` has {} values, not {}",
                    dst.len(),
                    src.len()
                )));
            }
            dst.copy_from_slice(src);
            Ok(())
        }
        let labels = &self.output_labels;
        match &mut self.backend {
            Backend::Tract(t) => {
                let result = t.execute(&self.path, &self.input_map, inputs)?;
                for (k, (o, r)) in self.output_map.iter().enumerate() {
                    let s = result[*o]
                        .try_as_plain_ram()
                        .and_then(|r| r.as_slice::<f32>())
                        .map_err(|e| model_err(&self.path, e))?;
                    let s =
                        s.get(r.clone()).filter(|_| s.len() == t.lens[*o]).ok_or_else(|| {
                            PolicyError::Model(format!(
                                "{}: output {} changed size",
                                self.path, labels[k]
                            ))
                        })?;
                    copy(&self.path, &labels[k], s, &mut outputs[k])?;
                }
            }
            Backend::Native(n) => {
                n.set_inputs(&self.input_map, inputs)?;
                n.run();
                for (k, (o, r)) in self.output_map.iter().enumerate() {
                    copy(&self.path, &labels[k], &n.value(*o)[r.clone()], &mut outputs[k])?;
                }
            }
        }
        Ok(())
    }

    /// Where the time goes (for benchmarks, not the control path): runs the plan `runs` times on
    /// `inputs` (bind order) timing every node, and returns each node's mean time, slowest first.
    /// With `detail` the operator is its full description (e.g. the matmul kernel tract chose;
    /// for the native engine, the ONNX operator a step comes from).
    pub fn profile(
        &mut self,
        inputs: &[&[f32]],
        runs: usize,
        detail: bool,
    ) -> Result<Vec<NodeTime>, PolicyError> {
        match &mut self.backend {
            Backend::Tract(t) => t.profile(&self.path, &self.input_map, inputs, runs, detail),
            Backend::Native(n) => {
                n.set_inputs(&self.input_map, inputs)?;
                let mut rows = n.profile(runs);
                if !detail {
                    rows.iter_mut().for_each(|r| r.detail.clear());
                }
                Ok(rows)
            }
        }
    }
}
impl TractPlan {
    fn execute(
        &mut self,
        path: &str,
        input_map: &[usize],
        inputs: &[&[f32]],
    ) -> Result<TVec<TValue>, PolicyError> {
        let values = self.feed(path, input_map, inputs)?;
        let state =
            self.state.as_mut().ok_or_else(|| PolicyError::Model("engine state lost".into()))?;
        state.run(values).map_err(|e| model_err(path, e))
    }

    /// Writes `inputs` (bind order) into the kept tensors; returns the plan's input values.
    fn feed(
        &mut self,
        path: &str,
        input_map: &[usize],
        inputs: &[&[f32]],
    ) -> Result<TVec<TValue>, PolicyError> {
        for (k, &ix) in input_map.iter().enumerate() {
            let t = Arc::get_mut(&mut self.tensors[ix])
                .ok_or_else(|| PolicyError::Model(format!("{path}: input tensor still in use")))?;
            let mut ram = t.try_as_plain_ram_mut().map_err(|e| model_err(path, e))?;
            let dst = ram.as_slice_mut::<f32>().map_err(|e| model_err(path, e))?;
            if dst.len() != inputs[k].len() {
                return Err(PolicyError::BadInput(format!(
                    "input `{}` needs {} values, got {}",
                    self.inputs[ix].0,
                    dst.len(),
                    inputs[k].len()
                )));
            }
            dst.copy_from_slice(inputs[k]);
        }
        Ok(self.tensors.iter().map(|t| t.clone().into_tvalue()).collect())
    }

    fn profile(
        &mut self,
        path: &str,
        input_map: &[usize],
        inputs: &[&[f32]],
        runs: usize,
        detail: bool,
    ) -> Result<Vec<NodeTime>, PolicyError> {
        let mut total = Vec::<f64>::new();
        for _ in 0..runs {
            let values = self.feed(path, input_map, inputs)?;
            let state = self
                .state
                .as_mut()
                .ok_or_else(|| PolicyError::Model("engine state lost".into()))?;
            state
                .run_plan_with_eval(values, |session, op_state, node, input| {
                    let t0 = std::time::Instant::now();
                    let r = tract_onnx::tract_core::plan::eval(session, op_state, node, input);
                    if total.len() <= node.id {
                        total.resize(node.id + 1, 0.0);
                    }
                    total[node.id] += t0.elapsed().as_secs_f64();
                    r
                })
                .map_err(|e| model_err(path, e))?;
        }
        let state =
            self.state.as_ref().ok_or_else(|| PolicyError::Model("engine state lost".into()))?;
        let model = state.model();
        let mut rows: Vec<NodeTime> = total
            .iter()
            .enumerate()
            .filter(|(_, t)| **t > 0.0)
            .map(|(id, t)| {
                let node = model.node(id);
                NodeTime {
                    op: node.op().name().to_string(),
                    detail: if detail { format!("{:?}", node.op()) } else { String::new() },
                    node: node.name.clone(),
                    output: node
                        .outputs
                        .first()
                        .map(|o| format!("{:?}", o.fact))
                        .unwrap_or_default(),
                    micros: t / runs.max(1) as f64 * 1e6,
                }
            })
            .collect();
        rows.sort_by(|a, b| b.micros.total_cmp(&a.micros));
        Ok(rows)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A toy graph: value ids with their producers.
    fn toy(v: &u32) -> Producer<u32> {
        match v {
            // 0 = Reshape(1); 1 = Concat(2 [1, 4], 3 [1, 6]); 3 = Identity(4);
            // 4 = Concat(5 [1, 3], 6 [1, 3]); 6 = Concat(7 [1, 1], 8 [1, 2]).
            0 => Producer::View(1),
            1 => Producer::Concat { axis: 1, parts: vec![(2, vec![1, 4]), (3, vec![1, 6])] },
            3 => Producer::View(4),
            4 => Producer::Concat { axis: 1, parts: vec![(5, vec![1, 3]), (6, vec![1, 3])] },
            6 => Producer::Concat { axis: 1, parts: vec![(7, vec![1, 1]), (8, vec![1, 2])] },
            _ => Producer::Other,
        }
    }

    #[test]
    fn a_slice_is_followed_through_views_and_nested_concatenations_while_exact() {
        assert_eq!(resolve_slice(0, 0..4, toy), (2, 0..4));
        assert_eq!(resolve_slice(0, 1..3, toy), (2, 1..3));
        // 4..10 of 0 is all of 3, i.e. of 4; 7..10 is 6, whose 1..3 is 8.
        assert_eq!(resolve_slice(0, 4..10, toy), (4, 0..6));
        assert_eq!(resolve_slice(0, 7..10, toy), (6, 0..3));
        assert_eq!(resolve_slice(0, 8..10, toy), (8, 0..2));
        assert_eq!(resolve_slice(0, 7..8, toy), (7, 0..1));
        // Stops where a slice crosses parts, at the concatenation it crosses.
        assert_eq!(resolve_slice(0, 3..5, toy), (1, 3..5));
        assert_eq!(resolve_slice(0, 6..8, toy), (4, 2..4));
    }
}
