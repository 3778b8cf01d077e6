//! What every PNG of the `reflex` tool shares: the text font (DejaVu Sans,
//! embedded from the `dejavu` crate, so no system font is needed), the
//! series colours and plotters' error as anyhow's.

use anyhow::anyhow;
use plotters::style::{FontStyle, RGBColor};

/// The font family name every text of a plot uses.
pub const FONT: &str = "sans-serif";

/// Makes [`FONT`] the embedded DejaVu Sans; call before drawing. Registering
/// twice is harmless.
pub fn register_font() -> anyhow::Result<()> {
    plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
        .map_err(|_| anyhow!("the embedded DejaVu Sans font is not a usable TTF"))
}

const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// The `i`-th series colour (a fixed palette, repeating).
pub fn color(i: usize) -> RGBColor {
    COLORS[i % COLORS.len()]
}

/// plotters' drawing error as an anyhow error.
pub fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("drawing: {e}")
}
