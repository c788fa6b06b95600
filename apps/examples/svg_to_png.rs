//! Renders an SVG written by `femor_cli::plot` (e.g. a bench plot) to PNG at twice its size.
//!
//! `cargo run --release -p femor --example svg_to_png -- plot.svg plot.png`

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (Some(src), Some(dst)) = (args.get(1), args.get(2)) else {
        return Err("usage: svg_to_png IN.svg OUT.png".into());
    };
    let svg = std::fs::read_to_string(src)?;
    std::fs::write(dst, femor_cli::plot::svg_to_png(&svg, 2.0)?)?;
    Ok(())
}
