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

use std::path::Path;

use serde::Deserialize;
use tract_onnx::{prelude::*, tract_hir::infer::Factoid};

use crate::{PolicyError, native::NativeEngine};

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
    /// For each bound output (caller order), its model output index.
    output_map: Vec<usize>,
}

enum Backend {
    Tract(TractPlan),
    Native(NativeEngine),
}

struct TractPlan {
    inputs: Vec<(String, Vec<usize>)>,
    outputs: Vec<String>,
    state: Option<TypedSimpleState>,
    /// Input tensors in model order, written in place each step.
    tensors: Vec<Arc<Tensor>>,
}

/// One node of an optimized plan and its mean time per run ([`Engine::profile`]).
#[derive(Debug, Clone)]
pub struct NodeTime {
    /// The operator (after tract's optimization, e.g. `OptMatMul`).
    pub op: String,
    /// The operator's full description, when asked for (kernels, geometry).
    pub detail: String,
    /// The node's name (from the ONNX graph, with tract's suffixes).
    pub node: String,
    /// Its first output's type and shape.
    pub output: String,
    /// Mean time per run, microseconds.
    pub micros: f64,
}

pub(crate) fn model_err(path: &str, e: impl std::fmt::Display) -> PolicyError {
    PolicyError::Model(format!("{path}: {e}"))
}

/// The fixed shape of model input `name` of `path`: its `declared` concrete shape, else the
/// policy's (in `shapes`); both present and different, or neither, is an error naming the input.
pub(crate) fn input_shape(
    path: &str,
    name: &str,
    declared: Option<Vec<usize>>,
    shapes: &[(&str, &[usize])],
) -> Result<Vec<usize>, PolicyError> {
    let wanted = shapes.iter().find(|(n, _)| *n == name).map(|(_, s)| s.to_vec());
    match (declared, wanted) {
        (Some(d), Some(w)) if d != w => Err(model_err(
            path,
            format!("input `{name}` has shape {d:?}, the policy expects {w:?}"),
        )),
        (Some(d), _) => Ok(d),
        (None, Some(w)) => Ok(w),
        (None, None) => Err(model_err(path, format!("input `{name}` has no fixed shape"))),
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
        let plan = model
            .into_typed()
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .map_err(|e| model_err(&p, e))?;
        let tensors = inputs
            .iter()
            .map(|(_, s)| Tensor::zero::<f32>(s).map(Arc::new))
            .collect::<TractResult<Vec<_>>>()
            .map_err(|e| model_err(&p, e))?;
        let state = Some(plan.spawn().map_err(|e| model_err(&p, e))?);
        Ok(TractPlan { inputs, outputs, state, tensors })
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

    /// Fixes the order in which [`Engine::run`] takes inputs and returns outputs. Every model
    /// input must be named exactly once; returns one zeroed buffer per output, sized by a trial
    /// run on zeros.
    pub fn bind(
        &mut self,
        inputs: &[&str],
        outputs: &[String],
    ) -> Result<Vec<Vec<f32>>, PolicyError> {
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
            input_map.push(ix);
        }
        if let Some((name, _)) =
            model_inputs.iter().enumerate().find(|(i, _)| !input_map.contains(i)).map(|(_, x)| x)
        {
            return Err(PolicyError::Model(format!(
                "{}: model input `{name}` is not fed by the policy",
                self.path
            )));
        }
        let mut output_map = Vec::new();
        for name in outputs {
            output_map.push(self.outputs().iter().position(|n| n == name).ok_or_else(|| {
                PolicyError::Model(format!(
                    "{}: the model has no output `{name}` (it has {:?})",
                    self.path,
                    self.outputs()
                ))
            })?);
        }
        let zeros: Vec<Vec<f32>> =
            input_map.iter().map(|&i| vec![0.0; model_inputs[i].1.iter().product()]).collect();
        self.input_map = input_map;
        self.output_map = output_map;
        let slices: Vec<&[f32]> = zeros.iter().map(Vec::as_slice).collect();
        let mut out: Vec<Vec<f32>> = vec![Vec::new(); outputs.len()];
        self.run_into(&slices, &mut out, true)?;
        for o in &mut out {
            o.fill(0.0);
        }
        Ok(out)
    }

    /// Runs one step: `inputs` in bind order, outputs copied into `outputs` (bind order).
    pub fn run(&mut self, inputs: &[&[f32]], outputs: &mut [Vec<f32>]) -> Result<(), PolicyError> {
        self.run_into(inputs, outputs, false)
    }

    /// One run; `sizing` lets the outputs take the model's sizes (else a size change is an
    /// error, and nothing allocates).
    fn run_into(
        &mut self,
        inputs: &[&[f32]],
        outputs: &mut [Vec<f32>],
        sizing: bool,
    ) -> Result<(), PolicyError> {
        fn copy(
            path: &str,
            name: &str,
            src: &[f32],
            dst: &mut Vec<f32>,
            sizing: bool,
        ) -> Result<(), PolicyError> {
            if sizing {
                dst.clear();
                dst.extend_from_slice(src);
            } else if src.len() != dst.len() {
                return Err(PolicyError::Model(format!("{path}: output {name} changed size")));
            } else {
                dst.copy_from_slice(src);
            }
            Ok(())
        }
        match &mut self.backend {
            Backend::Tract(t) => {
                let result = t.execute(&self.path, &self.input_map, inputs)?;
                for (k, &o) in self.output_map.iter().enumerate() {
                    let s = result[o]
                        .try_as_plain_ram()
                        .and_then(|r| r.as_slice::<f32>())
                        .map_err(|e| model_err(&self.path, e))?;
                    copy(&self.path, &t.outputs[o], s, &mut outputs[k], sizing)?;
                }
            }
            Backend::Native(n) => {
                n.set_inputs(&self.input_map, inputs)?;
                n.run();
                for (k, &o) in self.output_map.iter().enumerate() {
                    copy(&self.path, &n.outputs()[o], n.output(o), &mut outputs[k], sizing)?;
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
