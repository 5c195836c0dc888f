//! Scenario edits by dotted keys (`material.friction`, `stage.2.strain`, `stage.drained.lateral`)
//! on the TOML document itself, so that comments and layout survive: what `[vary]` of a study,
//! `[parameters]` of a calibration and `Scenario.set` in Python change.

use std::fmt;

/// A dotted key that names nothing the document can hold (a stage that is not there, a value
/// taken for a table); the message names the key.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyError(pub String);

impl fmt::Display for KeyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for KeyError {}

/// The keys of a dotted path, each non-empty.
pub fn split(path: &str) -> Result<Vec<&str>, KeyError> {
    let keys: Vec<&str> = path.split('.').map(str::trim).collect();
    if keys.iter().any(|k| k.is_empty()) {
        return Err(KeyError(format!(
            "{path:?}: a dotted path of TOML keys, e.g. \"material.friction\" or \"stage.2.strain\""
        )));
    }
    Ok(keys)
}

/// The `[[stage]]` table that `which` names: its number N from 1 in the file's order, or its
/// `name` (or, when unnamed, its `type`, as the run names it).
fn stage<'d>(
    doc: &'d mut dyn toml_edit::TableLike,
    which: &str,
    path: &str,
) -> Result<&'d mut toml_edit::Table, KeyError> {
    let stages = doc
        .get_mut("stage")
        .and_then(|s| s.as_array_of_tables_mut())
        .ok_or_else(|| KeyError(format!("{path:?}: the scenario has no [[stage]]")))?;
    let count = stages.len();
    let named = |t: &toml_edit::Table| {
        t.get("name")
            .or_else(|| t.get("type"))
            .and_then(|v| v.as_str())
            .map(str::to_string)
    };
    let index = match which.parse::<usize>() {
        Ok(n) if (1..=count).contains(&n) => n - 1,
        Ok(n) => {
            return Err(KeyError(format!(
                "{path:?}: stage {n}, but the scenario has {count} [[stage]] tables (stage.N \
                 counts from 1 in the file's order)"
            )))
        }
        Err(_) => {
            let names: Vec<String> = stages.iter().filter_map(named).collect();
            let hits: Vec<usize> = stages
                .iter()
                .enumerate()
                .filter(|(_, t)| named(t).as_deref() == Some(which))
                .map(|(k, _)| k)
                .collect();
            match hits.as_slice() {
                [k] => *k,
                [] => {
                    return Err(KeyError(format!(
                        "{path:?}: no stage is named {which:?} (the stages: {}); a stage is \
                         stage.N (from 1) or stage.NAME",
                        names.join(", ")
                    )))
                }
                _ => {
                    return Err(KeyError(format!(
                        "{path:?}: {} stages are named {which:?}; address one as stage.N (from 1)",
                        hits.len()
                    )))
                }
            }
        }
    };
    Ok(stages.get_mut(index).expect("index checked"))
}

/// The table that the keys before the last one lead to (created where missing), and that key.
pub fn table_for<'d>(
    doc: &'d mut toml_edit::DocumentMut,
    path: &str,
) -> Result<(&'d mut dyn toml_edit::TableLike, String), KeyError> {
    let keys = split(path)?;
    let (last, parents) = keys.split_last().expect("split gives at least one key");
    let mut table: &mut dyn toml_edit::TableLike = doc.as_table_mut();
    let mut i = 0;
    while i < parents.len() {
        let k = parents[i];
        if k == "stage" && i == 0 {
            let which = parents.get(1).ok_or_else(|| {
                KeyError(format!(
                    "{path:?}: a stage's key is stage.N.KEY (N from 1 in the file's order) or \
                     stage.NAME.KEY"
                ))
            })?;
            table = stage(table, which, path)?;
            i += 2;
            continue;
        }
        if table.get(k).is_none() {
            table.insert(k, toml_edit::Item::Table(toml_edit::Table::new()));
        }
        let item = table.get_mut(k).expect("inserted");
        table = match item {
            toml_edit::Item::Table(t) => t,
            toml_edit::Item::Value(toml_edit::Value::InlineTable(t)) => t,
            _ => return Err(KeyError(format!("{path:?}: {k:?} is a value, not a table"))),
        };
        i += 1;
    }
    Ok((table, last.to_string()))
}

/// Sets the value at `path` (tables created where missing).
pub fn set(
    doc: &mut toml_edit::DocumentMut,
    path: &str,
    value: toml_edit::Value,
) -> Result<(), KeyError> {
    let (table, key) = table_for(doc, path)?;
    // A fresh value carries no decor of its own: give it the usual single spaces.
    let mut value = value;
    value.decor_mut().clear();
    table.insert(&key, toml_edit::Item::Value(value));
    Ok(())
}

/// The item at `path`, if set.
pub fn get(doc: &toml_edit::DocumentMut, path: &str) -> Result<Option<toml_edit::Item>, KeyError> {
    let mut doc = doc.clone();
    let (table, key) = table_for(&mut doc, path)?;
    Ok(table.get(&key).cloned())
}

/// A value as it is written in TOML, without surrounding decor (`0.3`, `"70 %"`).
pub fn text(v: &toml_edit::Value) -> String {
    let mut v = v.clone();
    v.decor_mut().clear();
    v.to_string().trim().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = "# a scenario\nversion = 1\n[material]\nfriction = 0.5 # mu\n\n\
                       [[stage]]\ntype = \"isotropic\"\nstress = \"100 kPa\"\n\n\
                       [[stage]]\nname = \"drained\"\ntype = \"triaxial\"\naxial_strain = \"5 %\"\n";

    #[test]
    fn sets_by_number_and_name_keeping_comments() {
        let mut d: toml_edit::DocumentMut = DOC.parse().unwrap();
        set(&mut d, "material.friction", 0.3.into()).unwrap();
        set(&mut d, "stage.2.axial_strain", "10 %".into()).unwrap();
        set(&mut d, "stage.isotropic.stress", "200 kPa".into()).unwrap();
        set(&mut d, "contact.rolling_resistance", 0.1.into()).unwrap();
        let t = d.to_string();
        assert!(t.contains("# a scenario"));
        assert!(t.contains("friction = 0.3"), "{t}");
        let back: toml::Table = toml::from_str(&t).unwrap();
        assert_eq!(back["stage"][1]["axial_strain"].as_str(), Some("10 %"));
        assert_eq!(back["stage"][0]["stress"].as_str(), Some("200 kPa"));
        assert_eq!(back["contact"]["rolling_resistance"].as_float(), Some(0.1));
        assert_eq!(
            text(
                get(&d, "stage.drained.axial_strain")
                    .unwrap()
                    .unwrap()
                    .as_value()
                    .unwrap()
            ),
            "\"10 %\""
        );
    }

    #[test]
    fn refuses_what_is_not_there() {
        let mut d: toml_edit::DocumentMut = DOC.parse().unwrap();
        for (path, says) in [
            ("stage.3.strain", "has 2 [[stage]]"),
            ("stage.undrained.strain", "no stage is named \"undrained\""),
            ("material.friction.x", "is a value, not a table"),
            ("material..friction", "a dotted path"),
            ("stage.strain", "stage.N.KEY"),
        ] {
            let e = set(&mut d, path, 1.into()).unwrap_err();
            assert!(e.0.contains(says), "{path}: {e}");
        }
    }
}
