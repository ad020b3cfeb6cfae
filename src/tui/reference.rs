//! Owns: the real-mocap reference values the quality metrics are shown beside: the benchmark's
//! reference row of `bench/table1.json`, read into the binary at compile time and parsed loosely,
//! so a missing value shows as "–" and no shape of that file stops the build.

use std::sync::OnceLock;

use serde_json::Value;

/// Metrics of real motion capture (held-out clips), where the benchmark gives them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reference {
    /// Fraction of in-contact foot-frames sliding faster than 0.5 m/s.
    pub foot_skate: Option<f64>,
    /// m/s³.
    pub jitter: Option<f64>,
    /// Key error (metres) over the posed joints.
    pub key_error_m: Option<f64>,
}

impl Reference {
    /// From the benchmark's JSON: a `reference` (or `real`) object, else a row whose method
    /// names real clips; every field optional. Unreadable JSON gives no values.
    pub fn from_json(text: &str) -> Reference {
        let Ok(json) = serde_json::from_str::<Value>(text) else {
            return Reference::default();
        };
        let row = ["reference", "real", "real_clips"].iter().find_map(|k| json.get(k).filter(|v| v.is_object())).or_else(|| {
            json.get("rows")?.as_array()?.iter().find(|r| {
                let m = r.get("method").and_then(Value::as_str).unwrap_or("").to_ascii_lowercase();
                m.contains("real") || m.contains("reference") || m.contains("mocap")
            })
        });
        let Some(row) = row else {
            return Reference::default();
        };
        let number = |names: &[&str]| names.iter().find_map(|n| row.get(n).and_then(Value::as_f64)).filter(|v| v.is_finite());
        Reference {
            foot_skate: number(&["footskate", "foot_skate", "FootSkate"]),
            jitter: number(&["jitter", "Jitter"]),
            key_error_m: number(&["ke", "key_error", "key_error_m", "KE"]),
        }
    }

    /// The reference of the benchmark shipped with this build.
    pub fn bench() -> Reference {
        static BENCH: OnceLock<Reference> = OnceLock::new();
        *BENCH.get_or_init(|| Reference::from_json(include_str!("../../bench/table1.json")))
    }
}
