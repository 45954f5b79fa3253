//! PNG pictures beside the verification report (plotters). A picture that
//! cannot be drawn (no fonts, unwritable folder) is a warning, never a
//! failed check.

use std::path::Path;

use plotters::prelude::*;

/// One curve: a label, its points, and whether it is drawn as a line
/// (reference) or as markers (computed).
pub struct Curve {
    /// Legend text.
    pub label: String,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
    /// Line (true) or markers (false).
    pub line: bool,
    /// Palette index (curves of one time share a colour).
    pub colour: usize,
}

/// Draw `curves` to `path` (PNG); prints a warning on failure.
pub fn lines(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    x: (f64, f64),
    y: (f64, f64),
    curves: &[Curve],
) {
    if let Err(e) = draw(path, title, x_label, y_label, x, y, curves) {
        eprintln!("warning: could not draw {}: {e}", path.display());
    } else {
        println!("picture: {}", path.display());
    }
}

fn draw(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    x: (f64, f64),
    y: (f64, f64),
    curves: &[Curve],
) -> Result<(), Box<dyn std::error::Error>> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .draw()?;
    for c in curves {
        let colour = Palette99::pick(c.colour).to_rgba();
        if c.line {
            chart
                .draw_series(LineSeries::new(
                    c.points.iter().copied(),
                    colour.stroke_width(2),
                ))?
                .label(c.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
                });
        } else {
            chart
                .draw_series(c.points.iter().map(|&p| Circle::new(p, 3, colour.filled())))?
                .label(c.label.clone())
                .legend(move |(x, y)| Circle::new((x + 9, y), 3, colour.filled()));
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}
