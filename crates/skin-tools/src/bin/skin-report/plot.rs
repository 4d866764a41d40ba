//! report.png: error against time per frame, log-log. One row per mesh and deformation: front
//! error on the left, image error on the right (with Cycles' published figures for the head).

use super::markdown::CYCLES;
use super::Row;
use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

type Series = (String, RGBColor, Vec<(f64, f64)>);

const METHODS: [(&str, RGBColor); 8] = [
    ("cached", RGBColor(200, 30, 30)),
    ("traced", RGBColor(30, 30, 200)),
    ("cached-paper", RGBColor(230, 130, 20)),
    ("traced-paper", RGBColor(20, 150, 150)),
    ("cached-exact", RGBColor(120, 60, 160)),
    ("cached-full", RGBColor(60, 160, 60)),
    ("cached-retess", RGBColor(240, 90, 160)),
    ("traced-retess", RGBColor(110, 110, 110)),
];

fn err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("plot: {e}")
}

/// One log-log panel; series with no points are left out.
fn panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    title: &str,
    y_desc: &str,
    series: &[Series],
    have_font: bool,
) -> Result<()> {
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.2.iter().copied())
        .filter(|p| p.0 > 0.0 && p.1 > 0.0)
        .collect();
    if all.is_empty() {
        return Ok(());
    }
    let (tmin, tmax) = all.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.0), b.max(p.0))
    });
    let (emin, emax) = all.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.1), b.max(p.1))
    });
    let mut chart = ChartBuilder::on(area);
    chart.margin(12);
    if have_font {
        chart
            .caption(title, ("sans-serif", 16))
            .x_label_area_size(36)
            .y_label_area_size(56);
    }
    let mut chart = chart
        .build_cartesian_2d(
            (tmin * 0.8..tmax * 1.25).log_scale(),
            (emin * 0.8..emax * 1.25).log_scale(),
        )
        .map_err(err)?;
    if have_font {
        chart
            .configure_mesh()
            .x_desc("time per frame (s)")
            .y_desc(y_desc)
            .x_label_formatter(&|v| format!("{v:.3}"))
            .y_label_formatter(&|v| format!("{v:.3}"))
            .draw()
            .map_err(err)?;
    }
    for (name, c, pts) in series {
        let mut pts: Vec<(f64, f64)> = pts
            .iter()
            .copied()
            .filter(|p| p.0 > 0.0 && p.1 > 0.0)
            .collect();
        if pts.is_empty() {
            continue;
        }
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let c = *c;
        let line = chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
            .map_err(err)?;
        if have_font {
            line.label(name.as_str()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
            });
        }
        chart
            .draw_series(pts.iter().map(|p| Circle::new(*p, 3, c.filled())))
            .map_err(err)?;
    }
    if have_font {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

pub(crate) fn plot(path: &Path, rows: &[Row]) -> Result<()> {
    let font = [
        "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/TTF/DejaVuSans.ttf",
    ]
    .iter()
    .find_map(|p| std::fs::read(p).ok());
    let have_font = match font {
        Some(bytes) => {
            let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, leaked).is_ok()
        }
        None => false,
    };
    let mut groups: Vec<(String, String)> = Vec::new();
    for r in rows {
        if !groups.contains(&(r.mesh.clone(), r.deformation.clone())) {
            groups.push((r.mesh.clone(), r.deformation.clone()));
        }
    }
    let (w, h) = (1500u32, 440 * groups.len().max(1) as u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let areas = root.split_evenly((groups.len().max(1), 2));
        for ((mesh, d), pair) in groups.iter().zip(areas.chunks(2)) {
            let of = |method: &str, y: &dyn Fn(&Row) -> f64| -> Vec<(f64, f64)> {
                rows.iter()
                    .filter(|r| &r.mesh == mesh && &r.deformation == d && r.method == method)
                    .map(|r| (r.time_s, y(r)))
                    .collect()
            };
            let front: Vec<Series> = METHODS
                .iter()
                .map(|(m, c)| (m.to_string(), *c, of(m, &|r| r.front)))
                .collect();
            panel(
                &pair[0],
                &format!("{mesh}, {d}: front error vs time"),
                "front relative RMSE",
                &front,
                have_font,
            )?;
            let mut image: Vec<Series> = ["cached", "traced", "cached-retess", "traced-retess"]
                .iter()
                .filter_map(|m| METHODS.iter().find(|x| x.0 == *m))
                .map(|(m, c)| (m.to_string(), *c, of(m, &|r| r.image)))
                .collect();
            if mesh == "LeePerrySmith" {
                image.push((
                    "Cycles (published; vs its 1024 spp)".into(),
                    RGBColor(0, 0, 0),
                    CYCLES.iter().map(|&(_, t, e)| (t, e)).collect(),
                ));
            }
            panel(
                &pair[1],
                &format!("{mesh}, {d}: image error vs time"),
                "image relative RMSE",
                &image,
                have_font,
            )?;
        }
        root.present().map_err(err)?;
    }
    if !have_font {
        println!("skin-report: no DejaVuSans.ttf found; report.png has curves but no text");
    }
    let png = skin_frame::output::encode_png_rgb8(w, h, &buf).map_err(anyhow::Error::msg)?;
    skin_core::atomic::write_atomic(path, &png)?;
    Ok(())
}
