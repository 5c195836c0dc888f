//! Mutated scenario and laboratory files never make validation panic: random byte changes,
//! truncations, and values replaced by extreme or ill-typed ones (NaN, 1e308, huge counts,
//! negative numbers, strings, tables) are either valid or rejected with a `ScenarioError`. The
//! default run tries 256 cases per property; `PROPTEST_CASES=10000` is the slow suite.

use conbal_scenario::{contact::parse_contact, parse};
use proptest::prelude::*;
use std::path::Path;

#[path = "common/mutate.rs"]
mod mutate;
use mutate::{replace_value, EXTREMES, LAB, SCENARIOS};

/// Validation of mutated text returns (never panics); both file kinds.
fn validate(text: &str) {
    let _ = parse(text, "fuzz.toml", Path::new("."));
    let _ = parse_contact(text, "fuzz.toml");
}

proptest! {
    #[test]
    fn replaced_values_are_valid_or_rejected(
        which in 0..SCENARIOS.len() + 1,
        line in 0usize..200,
        value in 0..EXTREMES.len(),
        again in 0usize..200,
        second in 0..EXTREMES.len(),
    ) {
        let base = if which == SCENARIOS.len() { LAB } else { SCENARIOS[which] };
        let once = replace_value(base, line, EXTREMES[value]);
        validate(&once);
        validate(&replace_value(&once, again, EXTREMES[second]));
    }

    #[test]
    fn changed_bytes_and_truncations_are_valid_or_rejected(
        which in 0..SCENARIOS.len() + 1,
        changes in proptest::collection::vec((0usize..100_000, any::<u8>()), 1..6),
        cut in 0usize..100_000,
    ) {
        let base = if which == SCENARIOS.len() { LAB } else { SCENARIOS[which] };
        let mut bytes = base.as_bytes().to_vec();
        for (at, b) in changes {
            let i = at % bytes.len();
            bytes[i] = b;
        }
        let text = String::from_utf8_lossy(&bytes).into_owned();
        validate(&text);
        let end = cut % (text.len() + 1);
        if text.is_char_boundary(end) {
            validate(&text[..end]);
        }
    }
}
