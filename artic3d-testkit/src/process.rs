//! What the benchmarks read about their own process (Linux `/proc/self`; NaN elsewhere), and
//! their JSON rows.

/// Peak resident set size of this process so far, in MiB (`VmHWM` of `/proc/self/status`).
pub fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// User + system CPU seconds of this process so far (`/proc/self/stat`, 100 ticks a second).
pub fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit_once(')').map_or("", |(_, r)| r).split_whitespace().collect();
    let tick = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN);
    (tick(11) + tick(12)) / 100.0
}

/// One benchmark result as a JSON object: the cells `[median, min, runs, cpu, peak_mib]` as a
/// child process printed them (runs comma-separated; anything unparsable becomes `null`).
pub fn json_row(case: &str, cells: &[&str; 5]) -> String {
    let num = |v: &str| v.parse::<f64>().map_or("null".to_string(), |x| format!("{x}"));
    let runs: Vec<String> = cells[2].split(',').map(num).collect();
    format!(
        "{{\"case\":\"{case}\",\"median_s\":{},\"min_s\":{},\"runs_s\":[{}],\"cpu_s\":{},\"peak_mib\":{}}}",
        num(cells[0]),
        num(cells[1]),
        runs.join(","),
        num(cells[3]),
        num(cells[4])
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn json_rows_are_json() {
        let row = super::json_row("unet", &["1.5", "1.25", "1.25,1.5,2", "3", "?"]);
        assert_eq!(
            row,
            r#"{"case":"unet","median_s":1.5,"min_s":1.25,"runs_s":[1.25,1.5,2],"cpu_s":3,"peak_mib":null}"#
        );
    }

    #[test]
    fn a_running_process_has_a_peak_and_cpu_time() {
        let v: Vec<u8> = vec![1; 8 << 20];
        assert!(v.iter().map(|&b| u64::from(b)).sum::<u64>() > 0);
        if cfg!(target_os = "linux") {
            assert!(super::peak_rss_mib() >= 8.0);
            assert!(super::cpu_seconds() >= 0.0);
        }
    }
}
