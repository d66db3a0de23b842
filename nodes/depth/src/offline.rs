//! The node's preprocessing on recorded arrays, for Python and for preprocessing recorded
//! depth: `rpl-depth-preprocess --config FILE --offline IN.npz OUT.npz`.
//!
//! `IN.npz` holds `depth`, `float32 [n, in_height, in_width]` in C order (metres, invalid
//! pixels as the camera gives them: `np.savez(path, depth=images)`). `OUT.npz` gets `depth`,
//! `float32 [n, out_height, out_width]`: each image through exactly the node's
//! [`Preprocessor::run`] and normalization; with `method: rpl` also `resized`, the same shape,
//! the resize of the filled image alone (metres, before the clip; what `cv2.resize` gives).
//! Per image, so no delay, DFSV or RSM (those belong to the stream, see [`crate::node`]).

use std::path::{Path, PathBuf};

use npyz::WriterBuilder;

use crate::{DepthError, Method, Preprocess, Preprocessor};

/// The array read from the input and written to the output.
pub const DEPTH: &str = "depth";
/// The unclipped resize in the output (method `rpl`).
pub const RESIZED: &str = "resized";

/// Why the offline preprocessing failed.
#[derive(Debug, thiserror::Error)]
pub enum OfflineError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The input array is missing or not `float32 [n, in_height, in_width]`.
    #[error("{path}: {message}")]
    Array {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The preprocessing refused an image.
    #[error("image {index}: {source}")]
    Depth {
        /// Index of the image in the input.
        index: usize,
        /// Why.
        source: DepthError,
    },
}

/// The preprocessed images, `out_height x out_width` each, one after the other.
#[derive(Debug, Clone, PartialEq)]
pub struct Processed {
    /// Images.
    pub n: usize,
    /// The observation's values (normalized as configured).
    pub depth: Vec<f32>,
    /// Method `rpl`: the unclipped resize in metres.
    pub resized: Option<Vec<f32>>,
}

/// `n` images of `cfg.in_height x cfg.in_width` (`images`, one after the other) through the
/// node's preprocessing.
pub fn process(cfg: &Preprocess, images: &[f32], n: usize) -> Result<Processed, OfflineError> {
    let (w, h, len) = (cfg.in_width, cfg.in_height, cfg.out_len());
    let mut pre = Preprocessor::new(cfg.clone());
    let mut depth = vec![0.0; n * len];
    let mut resized = (cfg.method == Method::Rpl).then(|| vec![0.0; n * len]);
    for index in 0..n {
        let err = |source| OfflineError::Depth { index, source };
        let img = images.get(index * w * h..(index + 1) * w * h).unwrap_or(&[]);
        let out = &mut depth[index * len..(index + 1) * len];
        pre.run("offline", img, w, h, out).map_err(err)?;
        pre.normalize_in_place(out);
        if let Some(r) = &mut resized {
            let out = &mut r[index * len..(index + 1) * len];
            pre.resize_unclipped("offline", img, w, h, out).map_err(err)?;
        }
    }
    Ok(Processed { n, depth, resized })
}

/// Reads `IN.npz`, preprocesses every image with `cfg` and writes `OUT.npz`; returns the
/// number of images.
pub fn run(cfg: &Preprocess, input: &Path, output: &Path) -> Result<usize, OfflineError> {
    let array = |message: String| OfflineError::Array { path: input.to_path_buf(), message };
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| OfflineError::Io { path, source }
    };
    let mut npz = npyz::npz::NpzArchive::open(input).map_err(io(input))?;
    let a = npz.by_name(DEPTH).map_err(io(input))?.ok_or_else(|| {
        array(format!("no array `{DEPTH}` (write it with np.savez(path, {DEPTH}=images))"))
    })?;
    let want = format!("float32 [n, {}, {}] (in_height, in_width)", cfg.in_height, cfg.in_width);
    let shape = a.shape().to_vec();
    let n = match shape[..] {
        [n, h, w] if (h, w) == (cfg.in_height as u64, cfg.in_width as u64) => n as usize,
        _ => return Err(array(format!("`{DEPTH}` has shape {shape:?}, want {want}"))),
    };
    if a.order() != npyz::Order::C {
        return Err(array(format!("`{DEPTH}` is in Fortran order, want C order")));
    }
    let images = a.into_vec::<f32>().map_err(|e| array(format!("`{DEPTH}` is not {want}: {e}")))?;
    let p = process(cfg, &images, n)?;
    write(output, &p, [n, cfg.out_height, cfg.out_width]).map_err(io(output))?;
    Ok(n)
}

fn write(path: &Path, p: &Processed, shape: [usize; 3]) -> std::io::Result<()> {
    let shape = shape.map(|s| s as u64);
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut npz = npyz::npz::NpzWriter::new(file);
    let arrays = [(DEPTH, Some(&p.depth)), (RESIZED, p.resized.as_ref())];
    for (name, values) in arrays {
        let Some(values) = values else { continue };
        let mut a = npz
            .array::<f32>(name, npyz::zip::write::FileOptions::default())?
            .default_dtype()
            .shape(&shape)
            .begin_nd()?;
        a.extend(values.iter().copied())?;
        a.finish()?;
    }
    npz.zip_writer().finish().map_err(std::io::Error::other)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rpl(w: usize, h: usize, ow: usize, oh: usize) -> Preprocess {
        Preprocess {
            method: Method::Rpl,
            in_width: w,
            in_height: h,
            out_width: ow,
            out_height: oh,
            near: 0.1,
            far: 2.0,
            nan: crate::Fill::Far,
            miss_depth: None,
            downsample: None,
            normalize: None,
        }
    }

    #[test]
    fn arrays_round_trip_through_npz_files_as_the_node_processes_them() {
        let cfg = rpl(20, 10, 8, 4);
        let images: Vec<f32> = (0..3 * 200).map(|i| 0.05 + (i % 37) as f32 * 0.08).collect();
        let dir = std::env::temp_dir().join(format!("rpl-depth-offline-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("tmp");
        let (inp, out) = (dir.join("in.npz"), dir.join("out.npz"));
        {
            let mut npz = npyz::npz::NpzWriter::create(&inp).expect("create");
            let mut a = npz
                .array::<f32>(DEPTH, Default::default())
                .expect("array")
                .default_dtype()
                .shape(&[3, 10, 20])
                .begin_nd()
                .expect("begin");
            a.extend(images.iter().copied()).expect("write");
            a.finish().expect("finish");
            npz.zip_writer().finish().expect("zip");
        }
        assert_eq!(run(&cfg, &inp, &out).expect("run"), 3);
        let mut npz = npyz::npz::NpzArchive::open(&out).expect("open");
        let read = |npz: &mut npyz::npz::NpzArchive<_>, name| {
            let a = npz.by_name(name).expect("read").expect("array");
            assert_eq!(a.shape(), [3, 4, 8]);
            a.into_vec::<f32>().expect("f32")
        };
        let (depth, resized) = (read(&mut npz, DEPTH), read(&mut npz, RESIZED));
        // Image by image, what the node's Preprocessor gives.
        let mut pre = Preprocessor::new(cfg.clone());
        for k in 0..3 {
            let img = &images[k * 200..(k + 1) * 200];
            let mut want = vec![0.0; 32];
            pre.resize_unclipped("x", img, 20, 10, &mut want).expect("resize");
            assert_eq!(resized[k * 32..(k + 1) * 32], want[..]);
            pre.run("x", img, 20, 10, &mut want).expect("run");
            pre.normalize_in_place(&mut want);
            assert_eq!(depth[k * 32..(k + 1) * 32], want[..]);
            assert!(want.iter().all(|v| (-0.5..=0.5).contains(v)));
        }
        // The wrong size is refused naming the array and the shape wanted.
        let err = run(&rpl(21, 10, 8, 4), &inp, &out).expect_err("size");
        assert!(err.to_string().contains("want float32 [n, 10, 21]"), "{err}");
        assert!(matches!(run(&cfg, &dir.join("none.npz"), &out), Err(OfflineError::Io { .. })));
        std::fs::remove_dir_all(&dir).expect("cleanup");
    }

    #[test]
    fn a_short_input_is_refused_with_the_image_index() {
        let err = process(&rpl(4, 4, 2, 2), &[1.0; 20], 2).expect_err("short");
        assert!(matches!(err, OfflineError::Depth { index: 1, .. }), "{err}");
    }
}
