//! `trace.csv`: the first test episode of a run, step by step (vehicle, target, distance), which
//! the report draws and `mag eval --trace` extends with columns of its own.

use std::path::Path;

use anyhow::Context;
use mag_sim::eval::Trace;

/// The columns of `trace.csv`, which `mag eval --trace` extends.
pub const TRACE_COLUMNS: [&str; 6] = ["step", "auv_x", "auv_y", "target_x", "target_y", "distance"];

/// Step `i` (from 0) of `t` in the columns of [`TRACE_COLUMNS`].
pub fn trace_fields(t: &Trace, i: usize) -> [String; 6] {
    [
        (i + 1).to_string(),
        t.auv[i][0].to_string(),
        t.auv[i][1].to_string(),
        t.target[i][0].to_string(),
        t.target[i][1].to_string(),
        t.distance[i].to_string(),
    ]
}

pub fn write_trace(path: &Path, t: &Trace) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_path(path).with_context(|| format!("creating {}", path.display()))?;
    w.write_record(TRACE_COLUMNS).with_context(|| format!("writing {}", path.display()))?;
    for i in 0..t.distance.len() {
        w.write_record(trace_fields(t, i)).with_context(|| format!("writing {}", path.display()))?;
    }
    w.flush().with_context(|| format!("writing {}", path.display()))
}

pub fn read_trace(path: &Path) -> anyhow::Result<Option<Trace>> {
    if !path.exists() {
        return Ok(None);
    }
    let mut r = csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    let mut t = Trace::default();
    for (i, row) in r.records().enumerate() {
        let line = i + 2;
        let row = row.with_context(|| format!("{} line {line}", path.display()))?;
        let f: Vec<f32> = row.iter().skip(1).map(|v| v.parse().unwrap_or(f32::NAN)).collect();
        anyhow::ensure!(
            f.len() == 5 && f.iter().all(|v| v.is_finite()),
            "{} line {line}: expected 5 finite numbers after the step",
            path.display()
        );
        t.auv.push([f[0], f[1]]);
        t.target.push([f[2], f[3]]);
        t.distance.push(f[4]);
    }
    Ok(Some(t))
}

#[cfg(test)]
mod tests {
    use mag_protocol::run_dir::RunDir;

    use super::*;

    #[test]
    fn traces_round_trip_and_a_damaged_line_is_named() {
        let dir = std::env::temp_dir().join(format!("mag-trace-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = RunDir::new(&dir).trace();
        let t = Trace {
            auv: vec![[1.5, -2.25], [1.75, -2.0]],
            target: vec![[3.0, 4.0], [3.125, 4.5]],
            distance: vec![6.5, 6.75],
            ..Trace::default()
        };
        write_trace(&path, &t).unwrap();
        let back = read_trace(&path).unwrap().unwrap();
        assert_eq!((back.auv, back.target, back.distance), (t.auv, t.target, t.distance));
        std::fs::write(&path, "step,auv_x,auv_y,target_x,target_y,distance\n1,0,0,0,0,0\n2,0,x,0,0,0\n")
            .unwrap();
        let e = read_trace(&path).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("trace.csv"), "{e}");
        assert!(read_trace(&dir.join("absent.csv")).unwrap().is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
