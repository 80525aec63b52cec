//! Reading the guest's results: the marker lines the cases print inside the VM.
//!
//! The guest's test binary runs with `--nocapture --test-threads=1`, so its serial output is one
//! case after another, each framed as
//! `@@RMP-HIL BEGIN name` … `@@RMP-HIL METRIC name key=value` … `@@RMP-HIL END name ok|FAILED secs`,
//! and the init script closes with `@@RMP-HIL EXIT code`.

use std::collections::BTreeMap;

use super::MARK;

/// What the guest said about one case.
#[derive(Debug, Clone, Default)]
pub struct CaseResult {
    /// `Some(true)` ok, `Some(false)` failed, `None` began but never ended (the guest died).
    pub ok: Option<bool>,
    /// Guest seconds the case took, when it ended.
    pub elapsed_s: Option<f64>,
    /// Every line between BEGIN and END (the case's own output, panics included).
    pub output: String,
    /// `(key, value)` pairs reported with `Ctx::metric`.
    pub metrics: Vec<(String, String)>,
}

/// The parsed serial output of one VM run.
#[derive(Debug, Clone, Default)]
pub struct GuestReport {
    /// Guest uptime (s) when `/init` started, from the BOOTED line.
    pub booted_at_s: Option<f64>,
    /// The inner test binary's exit status, from the EXIT line.
    pub exit_code: Option<i32>,
    /// Cases by name.
    pub cases: BTreeMap<String, CaseResult>,
    /// Lines outside any case (the test runner's own summary, init's messages).
    pub outside: String,
}

/// Parses the results stream. Marker lines may follow other text on the same line (libtest
/// prints `test name ... ` before a case starts), so a marker is found anywhere in a line.
pub fn parse(text: &str) -> GuestReport {
    let mut report = GuestReport::default();
    let mut current: Option<String> = None;
    for line in text.lines() {
        let Some(at) = line.find(MARK) else {
            match &current {
                Some(name) => {
                    let case = report.cases.entry(name.clone()).or_default();
                    case.output.push_str(line);
                    case.output.push('\n');
                }
                None => {
                    report.outside.push_str(line);
                    report.outside.push('\n');
                }
            }
            continue;
        };
        let before = &line[..at];
        if let (Some(name), false) = (&current, before.trim().is_empty()) {
            let case = report.cases.entry(name.clone()).or_default();
            case.output.push_str(before);
            case.output.push('\n');
        }
        let mut words = line[at + MARK.len()..].split_whitespace();
        match (words.next(), words.next()) {
            (Some("BOOTED"), uptime) => {
                report.booted_at_s = uptime.and_then(|u| u.parse().ok());
            }
            (Some("BEGIN"), Some(name)) => {
                report.cases.insert(name.to_string(), CaseResult::default());
                current = Some(name.to_string());
            }
            (Some("METRIC"), Some(name)) => {
                let kv = words.collect::<Vec<_>>().join(" ");
                let (k, v) = kv.split_once('=').unwrap_or((kv.as_str(), ""));
                let case = report.cases.entry(name.to_string()).or_default();
                case.metrics.push((k.to_string(), v.to_string()));
                case.output.push_str(&line[at..]);
                case.output.push('\n');
            }
            (Some("END"), Some(name)) => {
                let case = report.cases.entry(name.to_string()).or_default();
                case.ok = Some(words.next() == Some("ok"));
                case.elapsed_s = words.next().and_then(|s| s.parse().ok());
                let rest = words.collect::<Vec<_>>().join(" ");
                if !rest.is_empty() {
                    case.output.push_str(&rest);
                    case.output.push('\n');
                }
                current = None;
            }
            (Some("EXIT"), Some(code)) => {
                report.exit_code = code.parse().ok();
                current = None;
            }
            _ => {
                report.outside.push_str(line);
                report.outside.push('\n');
            }
        }
    }
    report
}

/// The last `n` lines of `text`, for error messages.
pub fn tail(text: &str, n: usize) -> String {
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_cases_metrics_and_exit() {
        let text = "\
@@RMP-HIL BOOTED 2.71 1.2
running 2 tests
test a ... 
@@RMP-HIL BEGIN a
hello
@@RMP-HIL METRIC a latency_us=42
@@RMP-HIL END a ok 1.5
ok
test b ... 
@@RMP-HIL BEGIN b
thread 'b' panicked at tests/hil.rs:1:1:
boom
@@RMP-HIL END b FAILED 0.2
FAILED
@@RMP-HIL EXIT 101
";
        let r = parse(text);
        assert_eq!(r.booted_at_s, Some(2.71));
        assert_eq!(r.exit_code, Some(101));
        let a = &r.cases["a"];
        assert_eq!(a.ok, Some(true));
        assert_eq!(a.elapsed_s, Some(1.5));
        assert_eq!(a.metrics, vec![("latency_us".into(), "42".into())]);
        assert!(a.output.contains("hello"));
        let b = &r.cases["b"];
        assert_eq!(b.ok, Some(false));
        assert!(b.output.contains("boom"));
        assert!(r.outside.contains("running 2 tests"));
    }

    #[test]
    fn a_case_cut_short_has_no_verdict() {
        let r = parse("@@RMP-HIL BEGIN c\npartial output\n");
        assert_eq!(r.cases["c"].ok, None);
        assert_eq!(r.exit_code, None);
    }
}
