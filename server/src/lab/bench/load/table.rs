//! The printed table of `pneumarm bench load`: one row per measurement, and the summary that
//! compares rows measured with and without a recording or Foxglove subscribers.

use super::{LoadFigures, RecordRow, SpinMode};
use crate::lab::bench::median_p99;

/// Columns of a row: name and width.
const COLUMNS: [(&str, usize); 28] = [
    ("mode", 8),
    ("spin_us", 7),
    ("slice_us", 8),
    ("qos_us", 6),
    ("clients", 7),
    ("p50_us", 6),
    ("p99_us", 6),
    ("max_us", 6),
    ("err_p99_us", 10),
    ("overruns", 8),
    ("wake50", 6),
    ("wake99", 6),
    ("wake999", 7),
    ("win_us", 6),
    ("spin_cpu", 8),
    ("loop_cpu", 8),
    ("http_cpu", 8),
    ("cli_cpu", 7),
    ("states", 6),
    ("lat50_ms", 8),
    ("lat99_ms", 8),
    ("latmax_ms", 9),
    ("fox", 3),
    ("fox_hz", 6),
    ("fox_lat99", 9),
    ("rec_s", 5),
    ("rec_miss", 8),
    ("rec_drop", 8),
];

pub(super) fn header() -> String {
    let cells: Vec<String> = COLUMNS.iter().map(|(n, w)| format!("{n:>w$}")).collect();
    cells.join(" ")
}

pub(super) fn row(mode: SpinMode, spin: f64, slice: f64, qos: i64, f: &LoadFigures) -> String {
    let spin_pct = 100.0 * f.wake.spin_ns as f64 * 1e-9 / f.seconds;
    let c = &f.clients_report;
    let values = [
        match mode {
            SpinMode::Adaptive => "adaptive".to_string(),
            SpinMode::Fixed => "fixed".to_string(),
        },
        format!("{spin:.0}"),
        format!("{slice:.0}"),
        if qos < 0 {
            "off".to_string()
        } else {
            qos.to_string()
        },
        f.clients.to_string(),
        format!("{:.0}", f.period.p50_us),
        format!("{:.0}", f.period.p99_us),
        format!("{:.0}", f.period.max_us),
        format!("{:.0}", f.period.error_p99_us),
        f.overruns.to_string(),
        format!("{:.0}", f.wake.late_quantile_us(0.5)),
        format!("{:.0}", f.wake.late_quantile_us(0.99)),
        format!("{:.0}", f.wake.late_quantile_us(0.999)),
        format!("{:.0}", f.wake.mean_window_us()),
        format!("{spin_pct:.1}%"),
        format!("{:.1}%", f.loop_cpu_pct),
        format!("{:.1}%", f.http_cpu_pct),
        format!("{:.1}%", c.cpu_pct),
        c.states.to_string(),
        format!("{:.2}", c.latency_p50_ms),
        format!("{:.2}", c.latency_p99_ms),
        format!("{:.2}", c.latency_max_ms),
        f.foxglove.to_string(),
        if f.foxglove == 0 {
            "-".into()
        } else {
            // State frames per subscriber and second.
            format!(
                "{:.1}",
                c.foxglove.states as f64 / f.foxglove as f64 / f.seconds
            )
        },
        if f.foxglove == 0 {
            "-".into()
        } else {
            format!("{:.2}", c.foxglove.latency_p99_ms)
        },
        f.record.map_or("-".into(), |r| format!("{:.1}", r.seconds)),
        f.record.map_or("-".into(), |r| r.missing.to_string()),
        f.record.map_or("-".into(), |r| r.dropped.to_string()),
    ];
    let mut cells: Vec<String> = COLUMNS
        .iter()
        .zip(values)
        .map(|((_, w), v)| format!("{v:>w$}"))
        .collect();
    if c.failed > 0 {
        cells.push(format!(" ({} clients failed)", c.failed));
    }
    if c.foxglove.failed > 0 {
        cells.push(format!(
            " ({} foxglove subscribers failed)",
            c.foxglove.failed
        ));
    }
    cells.join(" ")
}

/// The settings of a row other than `--record` and `--foxglove`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct RowKey {
    pub(super) mode: SpinMode,
    pub(super) spin_us: f64,
    pub(super) slice_us: f64,
    pub(super) qos_us: i64,
    pub(super) clients: usize,
}

/// For each row setting measured with more than one `--record` or `--foxglove` value: the
/// median of the p99 period errors per value and how many rows each median is of.
pub(super) fn compare(rows: &[(RowKey, RecordRow, usize, f64)]) -> Vec<String> {
    let mut keys: Vec<RowKey> = Vec::new();
    for (k, ..) in rows {
        if !keys.contains(k) {
            keys.push(*k);
        }
    }
    let mut out = Vec::new();
    for key in keys {
        let of_key: Vec<_> = rows.iter().filter(|r| r.0 == key).collect();
        let mut values: Vec<(RecordRow, usize)> = Vec::new();
        for r in &of_key {
            if !values.contains(&(r.1, r.2)) {
                values.push((r.1, r.2));
            }
        }
        if values.len() < 2 {
            continue;
        }
        let cells: Vec<String> = values
            .iter()
            .map(|&(rec, fox)| {
                let mut errors: Vec<f64> = of_key
                    .iter()
                    .filter(|r| (r.1, r.2) == (rec, fox))
                    .map(|r| r.3)
                    .collect();
                let n = errors.len();
                let (median, _) = median_p99(&mut errors);
                let rec = match rec {
                    RecordRow::Off => "off",
                    RecordRow::On => "on",
                };
                format!("record {rec}, foxglove {fox}: {median:.0} µs (of {n})")
            })
            .collect();
        out.push(format!(
            "median err_p99_us, {} clients: {}",
            key.clients,
            cells.join("; ")
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_summary_compares_medians_per_setting_value_against_value() {
        let key = |clients| RowKey {
            mode: SpinMode::Adaptive,
            spin_us: 1500.0,
            slice_us: 500.0,
            qos_us: 0,
            clients,
        };
        let (off, on) = (RecordRow::Off, RecordRow::On);
        let rows = [
            (key(200), off, 0, 10.0),
            (key(200), on, 0, 40.0),
            (key(200), off, 0, 30.0),
            (key(200), on, 0, 20.0),
            (key(200), off, 0, 20.0),
            (key(200), on, 0, 90.0),
            // One value only: nothing to compare.
            (key(0), off, 0, 5.0),
        ];
        assert_eq!(
            compare(&rows),
            [
                "median err_p99_us, 200 clients: record off, foxglove 0: 20 µs (of 3); record on, foxglove 0: 40 µs (of 3)"
            ]
        );
    }
}
