//! Pictures of a real-time run (`hapticell run`, `demo`): the force the
//! device rendered and the tool's path, drawn from the run's force.csv.

use std::io::{BufRead, BufReader};
use std::path::Path;

use anyhow::{Context, Result};

use super::plot::{Annotations, Labels, Series, plot};

/// Most rows drawn per curve: a longer run is thinned evenly to this.
const MAX_POINTS: usize = 20_000;

/// One row of force.csv: `t,x,y,z,fx,fy,fz,contact`.
#[derive(Debug, Clone, Copy)]
struct Row {
    t_s: f64,
    x_m: [f64; 3],
    f_n: [f64; 3],
    contact: bool,
}

fn parse(line: &str) -> Option<Row> {
    let v: Vec<f64> = line
        .split(',')
        .map(|f| f.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .ok()?;
    (v.len() == 8 && v.iter().all(|x| x.is_finite())).then(|| Row {
        t_s: v[0],
        x_m: [v[1], v[2], v[3]],
        f_n: [v[4], v[5], v[6]],
        contact: v[7] != 0.0,
    })
}

/// Writes `force.png` (the force's components and |F| against time,
/// contact shaded, the watchdog's events marked) and `tool-position.png`
/// (the tool's x, y, z against time) next to `force_csv`, whose `rows`
/// rows (about) it thins to 20,000 a curve. Returns the files' names.
pub fn run_plots(
    force_csv: &Path,
    rows: u64,
    events: &[(f64, &str)],
    title: &str,
) -> Result<Vec<String>> {
    let dir = force_csv.parent().unwrap_or(Path::new("."));
    let file = std::fs::File::open(force_csv)
        .with_context(|| format!("cannot read {}", force_csv.display()))?;
    let stride = (rows as usize / MAX_POINTS).max(1);
    let mut data = Vec::new();
    for (i, line) in BufReader::new(file).lines().enumerate() {
        let line = line.with_context(|| format!("cannot read {}", force_csv.display()))?;
        if i == 0 || (i - 1) % stride != 0 {
            continue;
        }
        if let Some(r) = parse(&line) {
            data.push(r);
        }
    }
    if data.is_empty() {
        return Ok(Vec::new());
    }
    let samples: Vec<ForceSample> = data.iter().map(|r| (r.t_s, r.f_n, r.contact)).collect();
    let marks = events.iter().map(|&(t, k)| (t, k.to_string())).collect();
    let t = format!("force rendered to the device: {title}");
    force_plot(&dir.join("force.png"), &t, &samples, marks)?;
    let spans = contact_spans(data.iter().map(|r| (r.t_s, r.contact)));
    let series: Vec<Series> = ["x", "y", "z"]
        .iter()
        .enumerate()
        .map(|(a, c)| Series::line(*c, data.iter().map(|r| (r.t_s, r.x_m[a] * 1e3)).collect()))
        .collect();
    let t = format!("tool position: {title}");
    plot(
        &dir.join("tool-position.png"),
        &Labels {
            title: &t,
            x: "time (s)",
            y: "position in the scene (mm)",
        },
        &series,
        &Annotations {
            spans,
            span_label: "contact".into(),
            marks: Vec::new(),
        },
    )?;
    Ok(vec!["force.png".into(), "tool-position.png".into()])
}

/// The intervals `(t0, t1)` (s) where `contact` holds, from samples in
/// time order.
pub fn contact_spans(samples: impl Iterator<Item = (f64, bool)>) -> Vec<(f64, f64)> {
    let mut spans = Vec::new();
    let mut start = None;
    let mut last = 0.0;
    for (t, c) in samples {
        match (c, start) {
            (true, None) => start = Some(t),
            (false, Some(t0)) => {
                spans.push((t0, t));
                start = None;
            }
            _ => {}
        }
        last = t;
    }
    if let Some(t0) = start {
        spans.push((t0, last));
    }
    spans
}

/// A force sample: time (s), force (N), contact.
pub type ForceSample = (f64, [f64; 3], bool);

/// The force on a tool against time: fx, fy, fz and |F| dashed over them
/// (so an fz equal to |F| is seen), contact shaded, `marks` as labelled
/// lines; `tool.png` of `simulate` and `force.png` of `run`.
pub fn force_plot(
    path: &Path,
    title: &str,
    samples: &[ForceSample],
    marks: Vec<(f64, String)>,
) -> Result<()> {
    let mut series: Vec<Series> = ["fx", "fy", "fz"]
        .iter()
        .enumerate()
        .map(|(a, c)| Series::line(*c, samples.iter().map(|s| (s.0, s.1[a])).collect()))
        .collect();
    series.push(Series::dashed(
        "|F|",
        samples
            .iter()
            .map(|s| (s.0, crate::scenario::norm(s.1)))
            .collect(),
    ));
    let notes = Annotations {
        spans: contact_spans(samples.iter().map(|s| (s.0, s.2))),
        span_label: "contact".into(),
        marks,
    };
    plot(
        path,
        &Labels {
            title,
            x: "time (s)",
            y: "force (N)",
        },
        &series,
        &notes,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_parse_and_bad_rows_are_skipped() {
        let r = parse("0.5,0.01,0.02,0.03,0,0,1.5,1").unwrap();
        assert_eq!(
            (r.t_s, r.x_m[2], r.f_n[2], r.contact),
            (0.5, 0.03, 1.5, true)
        );
        assert!(parse("t,x,y,z,fx,fy,fz,contact").is_none());
        assert!(parse("0.5,nan,0,0,0,0,0,0").is_none());
        assert!(parse("0.5,0,0").is_none());
    }
}
