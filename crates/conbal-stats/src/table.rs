//! A CSV file read as columns by header name: the form every figure and the critical-state
//! reader take `history.csv`, `contacts.csv` and `loci.csv` in.

use crate::history::Column;
use crate::StatsError;
use std::collections::HashMap;

/// A CSV file as columns by header name.
pub struct Table {
    cols: HashMap<String, Vec<f64>>,
    rows: usize,
}

impl Table {
    /// Parses a CSV with a header line; every other cell must be a number.
    pub fn parse(text: &str, file: &str) -> Result<Table, StatsError> {
        let mut lines = text
            .lines()
            .filter(|l| !l.trim().is_empty() && !l.starts_with('#'));
        let header: Vec<String> = lines
            .next()
            .ok_or_else(|| StatsError::Table(format!("{file}: empty file")))?
            .split(',')
            .map(|s| s.trim().to_string())
            .collect();
        let mut cols: Vec<Vec<f64>> = vec![Vec::new(); header.len()];
        let mut rows = 0;
        for (n, l) in lines.enumerate() {
            let cells: Vec<&str> = l.split(',').collect();
            if cells.len() != header.len() {
                return Err(StatsError::Table(format!(
                    "{file}: line {}: {} cells, the header has {}",
                    n + 2,
                    cells.len(),
                    header.len()
                )));
            }
            for (k, c) in cells.iter().enumerate() {
                cols[k].push(c.trim().parse::<f64>().map_err(|_| {
                    StatsError::Table(format!(
                        "{file}: line {}: `{}` = {c:?} is not a number",
                        n + 2,
                        header[k]
                    ))
                })?);
            }
            rows += 1;
        }
        Ok(Table {
            cols: header.into_iter().zip(cols).collect(),
            rows,
        })
    }

    /// A column of `history.csv`, or an error naming it.
    pub fn history(&self, c: Column) -> Result<&[f64], StatsError> {
        self.col(c.name())
    }

    /// A column, or an error naming it.
    pub fn col(&self, name: &str) -> Result<&[f64], StatsError> {
        self.cols
            .get(name)
            .map(|v| v.as_slice())
            .ok_or_else(|| StatsError::Table(format!("column `{name}` missing")))
    }

    /// Rows.
    pub fn rows(&self) -> usize {
        self.rows
    }
}
