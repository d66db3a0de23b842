//! PNG plots of a [`Summary`]: success rate against level, a panel per terrain family and a
//! line per policy (with its 95 % Wilson interval as whiskers), one file per direction, payload
//! and randomization. Text needs a TrueType font, found at run time ([`find_font`]): without
//! one the plots cannot be drawn and [`PlotError::NoFont`] says how to get one.

use std::{
    collections::BTreeMap,
    path::{Path, PathBuf},
    sync::OnceLock,
};

use plotters::{prelude::*, style::FontStyle};

use crate::{Direction, Rate, Summary};

/// Why plots were not drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// No TrueType font to write the labels with.
    #[error(
        "no TrueType font for the plots' text: set RPL_FONT to a .ttf file, or install one (e.g. \
         Debian's fonts-dejavu-core)"
    )]
    NoFont,
    /// A font file that could not be used.
    #[error("font {0}: {1}")]
    Font(PathBuf, String),
    /// Drawing or writing a plot.
    #[error("plot {0}: {1}")]
    Draw(PathBuf, String),
}

/// Where fonts usually are (Debian/Ubuntu, Fedora, Arch); `RPL_FONT` comes first.
const FONT_PATHS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// The font the plots use: `$RPL_FONT`, else the first of the usual places that exists.
pub fn find_font() -> Option<PathBuf> {
    std::env::var_os("RPL_FONT")
        .map(PathBuf::from)
        .into_iter()
        .chain(FONT_PATHS.iter().map(PathBuf::from))
        .find(|p| p.is_file())
}

/// Registers the font once per process (plotters keeps it for the process's life).
fn register_font() -> Result<(), PlotError> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    let path = find_font().ok_or(PlotError::NoFont)?;
    DONE.get_or_init(|| {
        let bytes = std::fs::read(&path).map_err(|e| e.to_string())?;
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| "not a TrueType font".to_string())
    })
    .clone()
    .map_err(|e| PlotError::Font(path, e))
}

/// The lines' colours (matplotlib's tab10), in policy order.
pub const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// One plot: the conditions, and per family per policy its levels.
type Panels = BTreeMap<String, BTreeMap<String, Vec<(f64, Rate)>>>;

/// Draws `success_<direction>[_payload<kg>][_randomized].png` into `dir` for each condition of
/// `summary`'s family tables; returns the files. Policies keep their colour across files
/// (their order of first appearance).
pub fn success_plots(summary: &Summary, dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    if summary.tables.is_empty() {
        return Ok(Vec::new());
    }
    register_font()?;
    let mut policies: Vec<&str> = Vec::new();
    let mut plots: BTreeMap<(Direction, u64, bool), Panels> = BTreeMap::new();
    for t in &summary.tables {
        if !policies.contains(&t.profile.as_str()) {
            policies.push(&t.profile);
        }
        let key = (t.direction, (t.payload * 1e3).round() as u64, t.randomization);
        let panels = plots.entry(key).or_default();
        for (family, levels) in &t.families {
            panels
                .entry(family.clone())
                .or_default()
                .insert(t.profile.clone(), levels.iter().map(|l| (l.level, l.rate)).collect());
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| PlotError::Draw(dir.into(), e.to_string()))?;
    let mut files = Vec::new();
    for ((direction, grams, randomized), panels) in &plots {
        let mut name = format!("success_{}", direction.name());
        let mut title = format!("{}: success rate by level, {}", summary.title, direction.name());
        if *grams > 0 {
            let kg = *grams as f64 / 1e3;
            name.push_str(&format!("_payload{kg}"));
            title.push_str(&format!(", payload {kg} kg"));
        }
        if *randomized {
            name.push_str("_randomized");
            title.push_str(", randomized");
        }
        let path = dir.join(format!("{name}.png"));
        draw(&path, &title, panels, &policies)
            .map_err(|e| PlotError::Draw(path.clone(), e.to_string()))?;
        files.push(path);
    }
    Ok(files)
}

/// Panel size (px).
const PANEL: (u32, u32) = (420, 320);
/// Height of the legend strip (px).
const LEGEND: u32 = 28;

fn draw(
    path: &Path,
    title: &str,
    panels: &Panels,
    policies: &[&str],
) -> Result<(), Box<dyn std::error::Error>> {
    let cols = panels.len().clamp(1, 3);
    let rows = panels.len().div_ceil(cols);
    let size = (PANEL.0 * cols as u32, PANEL.1 * rows as u32 + 40 + LEGEND);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 20))?;
    // One legend for every panel, in a strip under the title.
    let (legend, grid) = root.split_vertically(LEGEND);
    let per = (size.0 as usize / policies.len().max(1)).clamp(120, 260) as i32;
    for (i, p) in policies.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        let x = 12 + i as i32 * per;
        let y = LEGEND as i32 / 2;
        legend.draw(&PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3)))?;
        legend.draw(&Text::new(p.to_string(), (x + 30, y - 7), ("sans-serif", 14)))?;
    }
    let areas = grid.split_evenly((rows, cols));
    for (area, (family, lines)) in areas.iter().zip(panels) {
        let mut chart = ChartBuilder::on(area)
            .caption(family, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(32)
            .y_label_area_size(44)
            .build_cartesian_2d(-0.05f64..1.05f64, 0f64..1.05f64)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE)
            .x_desc("level")
            .y_desc("success")
            .y_label_formatter(&|y| format!("{:.0} %", 100.0 * y))
            .draw()?;
        for (profile, pts) in lines {
            let i = policies.iter().position(|p| p == profile).unwrap_or(0);
            let color = COLORS[i % COLORS.len()];
            // Each policy's whiskers a little to the side, so that equal rates stay readable.
            let dodge = (i as f64 - (policies.len() as f64 - 1.0) / 2.0) * 0.012;
            let pts: Vec<(f64, Rate)> = pts.iter().map(|(l, r)| (l + dodge, *r)).collect();
            chart.draw_series(LineSeries::new(
                pts.iter().map(|(l, r)| (*l, r.rate)),
                color.stroke_width(2),
            ))?;
            chart.draw_series(
                pts.iter().map(|(l, r)| PathElement::new(vec![(*l, r.lo), (*l, r.hi)], color)),
            )?;
            chart.draw_series(
                pts.iter().map(|(l, r)| Circle::new((*l, r.rate), 4, color.filled())),
            )?;
        }
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{FamilyTable, LevelRate, Outcomes};

    fn table(profile: &str, k: u64) -> FamilyTable {
        let levels = [0.0, 0.5, 1.0].map(|level| LevelRate { level, rate: Rate::of(k, 4) });
        FamilyTable {
            profile: profile.into(),
            direction: Direction::Forward,
            payload: 0.0,
            randomization: true,
            families: BTreeMap::from([("stairs_up".to_string(), levels.to_vec())]),
            outcomes: Outcomes::of(&[]),
        }
    }

    /// The mean row of the pixels of exactly `c`, and how many.
    fn rows_of(img: &[u8], width: usize, c: RGBColor) -> (f64, usize) {
        let (mut sum, mut n) = (0usize, 0usize);
        for (i, px) in img.chunks_exact(3).enumerate() {
            if px == [c.0, c.1, c.2] {
                sum += i / width;
                n += 1;
            }
        }
        (sum as f64 / n.max(1) as f64, n)
    }

    #[test]
    fn a_policy_that_always_succeeds_is_drawn_above_one_that_never_does() {
        if find_font().is_none() {
            eprintln!("skipped: no TrueType font here (RPL_FONT or fonts-dejavu-core)");
            return;
        }
        let summary = Summary {
            title: "t".into(),
            episodes: 24,
            revisions: Default::default(),
            tables: vec![table("always", 4), table("never", 0)],
            course: Vec::new(),
        };
        let dir = std::env::temp_dir().join(format!("rpl-eval-plot-{}", std::process::id()));
        let files = success_plots(&summary, &dir).expect("plots");
        assert_eq!(files, vec![dir.join("success_forward_randomized.png")]);
        let decoder = png::Decoder::new(std::io::BufReader::new(
            std::fs::File::open(&files[0]).expect("png"),
        ));
        let mut reader = decoder.read_info().expect("a PNG");
        let mut img = vec![0; reader.output_buffer_size().expect("size")];
        let info = reader.next_frame(&mut img).expect("pixels");
        assert_eq!((info.width, info.height), (PANEL.0, PANEL.1 + 40 + LEGEND));
        let (always, n1) = rows_of(&img, info.width as usize, COLORS[0]);
        let (never, n2) = rows_of(&img, info.width as usize, COLORS[1]);
        assert!(n1 > 100 && n2 > 100, "{n1} {n2} pixels of the two lines");
        // 100 % is near the top of the panel, 0 % near its bottom.
        assert!(always + 100.0 < never, "always at row {always}, never at row {never}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
