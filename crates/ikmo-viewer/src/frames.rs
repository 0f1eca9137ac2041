//! Frame selections as Python slices: `a:b:step`, `a:b`, `::10`, `7`, `-1`, and comma lists of
//! those (`0,60,120:196:20`). Negative numbers count from the end, like Python.

use crate::error::{Result, ViewerError};

/// Parses `spec` for a motion of `n_frames` frames into sorted, distinct frame indices.
///
/// # Errors
/// [`ViewerError::Usage`] for malformed items, a zero step, an index out of range or an empty
/// selection.
pub fn parse(spec: &str, n_frames: usize, option: &'static str) -> Result<Vec<usize>> {
    let n = n_frames as i64;
    let mut out = Vec::new();
    for item in spec.split(',').map(str::trim) {
        if item.is_empty() {
            return Err(ViewerError::usage(
                option,
                format!("empty item in {spec:?}"),
            ));
        }
        let parts: Vec<&str> = item.split(':').map(str::trim).collect();
        let num = |s: &str| -> Result<Option<i64>> {
            if s.is_empty() {
                Ok(None)
            } else {
                s.parse::<i64>().map(Some).map_err(|_| {
                    ViewerError::usage(option, format!("{s:?} in {item:?} is not a whole number"))
                })
            }
        };
        match parts.as_slice() {
            [single] => {
                let i = num(single)?.ok_or_else(|| ViewerError::usage(option, "empty index"))?;
                let k = if i < 0 { n + i } else { i };
                if !(0..n).contains(&k) {
                    return Err(ViewerError::usage(
                        option,
                        format!(
                            "frame {i} is out of range; the motion has {n_frames} frames (0..{})",
                            n - 1
                        ),
                    ));
                }
                out.push(k as usize);
            }
            [a, b] | [a, b, _] => {
                let step = if parts.len() == 3 {
                    num(parts[2])?.unwrap_or(1)
                } else {
                    1
                };
                if step == 0 {
                    return Err(ViewerError::usage(
                        option,
                        format!("step must not be zero in {item:?}"),
                    ));
                }
                // Python's slice.indices().
                let clamp = |v: Option<i64>, default: i64, lo: i64, hi: i64| -> i64 {
                    match v {
                        None => default,
                        Some(v) if v < 0 => (v + n).clamp(lo, hi),
                        Some(v) => v.clamp(lo, hi),
                    }
                };
                let (start, stop) = if step > 0 {
                    (clamp(num(a)?, 0, 0, n), clamp(num(b)?, n, 0, n))
                } else {
                    (
                        clamp(num(a)?, n - 1, -1, n - 1),
                        clamp(num(b)?, -1, -1, n - 1),
                    )
                };
                let mut i = start;
                while (step > 0 && i < stop) || (step < 0 && i > stop) {
                    out.push(i as usize);
                    i += step;
                }
            }
            _ => {
                return Err(ViewerError::usage(
                    option,
                    format!("{item:?}: expected a frame, a:b or a:b:step"),
                ))
            }
        }
    }
    out.sort_unstable();
    out.dedup();
    if out.is_empty() {
        return Err(ViewerError::usage(
            option,
            format!("{spec:?} selects no frames of a {n_frames}-frame motion"),
        ));
    }
    Ok(out)
}

/// The default ghost frames of an onion-skin figure: about `count` frames evenly spread over the
/// motion, always including the first and the last.
#[must_use]
pub fn evenly_spaced(n_frames: usize, count: usize) -> Vec<usize> {
    if n_frames <= 1 || count <= 1 {
        return vec![n_frames.saturating_sub(1)];
    }
    let count = count.min(n_frames);
    let mut out: Vec<usize> = (0..count)
        .map(|i| ((i as f64) * (n_frames - 1) as f64 / (count - 1) as f64).round() as usize)
        .collect();
    out.dedup();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slices_match_python() {
        // Expected values from Python: list(range(10)[s]).
        assert_eq!(parse("2:8:2", 10, "f").unwrap(), vec![2, 4, 6]);
        assert_eq!(parse(":", 4, "f").unwrap(), vec![0, 1, 2, 3]);
        assert_eq!(parse("::4", 10, "f").unwrap(), vec![0, 4, 8]);
        assert_eq!(parse("-3:", 10, "f").unwrap(), vec![7, 8, 9]);
        assert_eq!(parse("5:100", 8, "f").unwrap(), vec![5, 6, 7]);
        assert_eq!(parse("::-3", 10, "f").unwrap(), vec![0, 3, 6, 9]);
        assert_eq!(parse("-1", 10, "f").unwrap(), vec![9]);
        assert_eq!(parse("0, 5, 3:5", 10, "f").unwrap(), vec![0, 3, 4, 5]);
    }

    #[test]
    fn bad_selections_are_errors() {
        for bad in ["", "a:b", "1:2:0", "10", "-11", "5:2", "1:2:3:4", "1,,2"] {
            let e = parse(bad, 10, "--frames").unwrap_err();
            assert!(e.to_string().starts_with("--frames"), "{bad}: {e}");
        }
    }

    #[test]
    fn evenly_spaced_keeps_ends() {
        assert_eq!(evenly_spaced(196, 5), vec![0, 49, 98, 146, 195]);
        assert_eq!(evenly_spaced(3, 10), vec![0, 1, 2]);
        assert_eq!(evenly_spaced(1, 10), vec![0]);
    }
}
