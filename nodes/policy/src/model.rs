//! What both inference engines ([`crate::engine`]'s tract plan and [`crate::native`]) share about
//! a model: the fixed input shapes, errors naming the model, following a slice of an output back
//! through the nodes that only move it ([`resolve_slice`]), and the per-node profile rows. It
//! keeps the two engines from importing each other.
//!
//! What it does not do: no loading or running (that is each engine's).

use std::ops::Range;

use crate::PolicyError;

/// One node of an optimized plan and its mean time per run ([`crate::engine::Engine::profile`]).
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

/// How a value is made, as far as following a slice of it back is concerned.
pub(crate) enum Producer<V> {
    /// The value is `V`'s elements in the same flattened order (another shape at most).
    View(V),
    /// The concatenation of `parts` (each a value and its shape) along `axis`.
    Concat {
        /// The concatenation axis.
        axis: usize,
        /// The parts in order, with their shapes.
        parts: Vec<(V, Vec<usize>)>,
    },
    /// Anything else: the slice is taken from this value.
    Other,
}

/// Where elements `range` of the concatenation along `axis` of tensors of `shapes` come from,
/// when they are one contiguous run of one part: that part and the run's range in it
/// (flattened). None when the range crosses from one part (or one row of parts) to the next,
/// is empty, or the shapes do not concatenate.
pub(crate) fn concat_part(
    shapes: &[&[usize]],
    axis: usize,
    range: &Range<usize>,
) -> Option<(usize, Range<usize>)> {
    let first = shapes.first()?;
    if range.is_empty()
        || axis >= first.len()
        || shapes
            .iter()
            .any(|s| s.len() != first.len() || (0..s.len()).any(|d| d != axis && s[d] != first[d]))
    {
        return None;
    }
    // Each outer index (the dimensions before `axis`) holds every part's block in turn.
    let outer: usize = first[..axis].iter().product();
    let blocks: Vec<usize> = shapes.iter().map(|s| s[axis..].iter().product()).collect();
    let row: usize = blocks.iter().sum();
    if row == 0 || range.end > outer * row {
        return None;
    }
    let o = range.start / row;
    if (range.end - 1) / row != o {
        return None;
    }
    let at = range.start - o * row;
    let mut offset = 0;
    for (i, &b) in blocks.iter().enumerate() {
        if at >= offset && at + range.len() <= offset + b {
            let start = o * b + at - offset;
            return Some((i, start..start + range.len()));
        }
        offset += b;
    }
    None
}

/// Follows elements `range` of value `v` back through the producers that only move them whole
/// (views; a concatenation one part of which holds all of them), as long as they stay one
/// contiguous run of one value; returns that value and the run's range in it. `producer` tells
/// how a value is made. Stopping anywhere is correct (the slice is then copied out of that
/// value), so a malformed cyclic graph stops after [`MAX_HOPS`].
pub(crate) fn resolve_slice<V>(
    mut v: V,
    mut range: Range<usize>,
    producer: impl Fn(&V) -> Producer<V>,
) -> (V, Range<usize>) {
    for _ in 0..MAX_HOPS {
        match producer(&v) {
            Producer::View(src) => v = src,
            Producer::Concat { axis, parts } => {
                let shapes: Vec<&[usize]> = parts.iter().map(|(_, s)| s.as_slice()).collect();
                let Some((i, r)) = concat_part(&shapes, axis, &range) else {
                    return (v, range);
                };
                let Some((src, _)) = parts.into_iter().nth(i) else { return (v, range) };
                (v, range) = (src, r);
            }
            Producer::Other => return (v, range),
        }
    }
    (v, range)
}

/// The most producers [`resolve_slice`] follows.
const MAX_HOPS: usize = 1 << 16;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_range_inside_one_part_of_a_concatenation_maps_into_that_part() {
        // [1, 29] = [1, 15] ++ [1, 14] on the last axis.
        let (lower, upper): (&[usize], &[usize]) = (&[1, 15], &[1, 14]);
        assert_eq!(concat_part(&[lower, upper], 1, &(15..29)), Some((1, 0..14)));
        assert_eq!(concat_part(&[lower, upper], 1, &(20..22)), Some((1, 5..7)));
        assert_eq!(concat_part(&[lower, upper], 1, &(0..15)), Some((0, 0..15)));
        assert_eq!(concat_part(&[lower, upper], 1, &(10..20)), None, "across the parts");
        assert_eq!(concat_part(&[lower, upper], 1, &(3..3)), None, "empty");
        assert_eq!(concat_part(&[lower, upper], 1, &(15..30)), None, "past the end");
        // The only non-unit axis is not the last: [1, 3, 1] ++ [1, 2, 1] on axis 1.
        assert_eq!(concat_part(&[&[1, 3, 1], &[1, 2, 1]], 1, &(3..5)), Some((1, 0..2)));
        // Rows of parts: [2, 3] ++ [2, 2] on axis 1 is [a0 | b0 | a1 | b1].
        let (a, b): (&[usize], &[usize]) = (&[2, 3], &[2, 2]);
        assert_eq!(concat_part(&[a, b], 1, &(5..8)), Some((0, 3..6)));
        assert_eq!(concat_part(&[a, b], 1, &(3..5)), Some((1, 0..2)));
        assert_eq!(concat_part(&[a, b], 1, &(8..10)), Some((1, 2..4)));
        assert_eq!(concat_part(&[a, b], 1, &(4..6)), None, "from row 0 into row 1");
        // On the first axis each part is one run: [2, 3] ++ [1, 3].
        assert_eq!(concat_part(&[&[2, 3], &[1, 3]], 0, &(6..9)), Some((1, 0..3)));
        // Shapes that do not concatenate on that axis.
        assert_eq!(concat_part(&[&[2, 3], &[1, 3]], 1, &(0..1)), None);
        assert_eq!(concat_part(&[&[2, 3], &[2]], 0, &(0..1)), None);
        assert_eq!(concat_part(&[], 0, &(0..1)), None);
    }
}
