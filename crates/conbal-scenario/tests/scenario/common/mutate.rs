//! Mutations of the shipped input files, shared by the property tests of the scenario parser
//! (`conbal-scenario/tests/fuzz.rs`) and of the command line (`conbal/tests/fuzz_cli.rs`).
#![allow(dead_code)]

/// The shipped scenarios and laboratory file, the seeds of the mutations.
pub const SCENARIOS: [&str; 5] = [
    include_str!("../../../../../scenarios/quickstart.toml"),
    include_str!("../../../../../scenarios/triaxial3d.toml"),
    include_str!("../../../../../scenarios/report/fig9.toml"),
    include_str!("../../../../../scenarios/report/fig11.toml"),
    include_str!("../../../../../scenarios/report/fig7.toml"),
];
pub const LAB: &str = include_str!("../../../../../scenarios/contact-cycle.toml");

/// Values put in place of a value of the file.
pub const EXTREMES: [&str; 17] = [
    "nan",
    "\"NaN\"",
    "1e308",
    "-1e308",
    "\"1e308 Pa\"",
    "\"1e-308 mm\"",
    "-1",
    "0",
    "99999999999999",
    "\"x\"",
    "[]",
    "{}",
    "true",
    "[\"1 mm\", \"1 km\"]",
    "\"-0.5 %\"",
    "inf",
    "[\"1 um\", \"1 km\"]",
];

/// `text` with the value of its `line`-th `key = value` line replaced by `value`.
pub fn replace_value(text: &str, line: usize, value: &str) -> String {
    let assignments: Vec<usize> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| l.contains('=') && !l.trim_start().starts_with('#'))
        .map(|(i, _)| i)
        .collect();
    let target = assignments[line % assignments.len()];
    text.lines()
        .enumerate()
        .map(|(i, l)| {
            if i == target {
                let key = l.split('=').next().unwrap_or("");
                format!("{key}= {value}")
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}
