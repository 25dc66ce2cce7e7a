//! PNG output: the SVG of a figure rasterized by `resvg` (pure Rust). Text uses the system's
//! fonts (DejaVu Sans or another sans-serif); without any font installed the PNG has the
//! shapes but no text.

use resvg::{tiny_skia, usvg};

use super::{Figure, PlotError};

/// The figure as a PNG image of `figure.width × figure.height` pixels.
pub fn png(figure: &Figure) -> Result<Vec<u8>, PlotError> {
    svg_to_png(&figure.to_svg())
}

/// Rasterizes an SVG document at its own size.
pub fn svg_to_png(svg: &str) -> Result<Vec<u8>, PlotError> {
    let fonts = usvg::FontdbResolver::system();
    let resolvers = usvg::Resolvers {
        font: &fonts,
        ..usvg::Resolvers::default()
    };
    let tree = usvg::Tree::from_str(svg, &usvg::Options::default(), &resolvers)
        .map_err(|e| PlotError::Render(e.to_string()))?;
    let size = tree.size().to_int_size();
    let mut pixmap = tiny_skia::Pixmap::new(size.width(), size.height())
        .ok_or_else(|| PlotError::Render(format!("no {}×{} image", size.width(), size.height())))?;
    resvg::render(&tree, tiny_skia::Transform::default(), &mut pixmap.as_mut());
    pixmap
        .encode_png()
        .map_err(|e| PlotError::Render(e.to_string()))
}
