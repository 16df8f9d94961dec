//! `--vary KEY=DRAW` and `--set KEY=VALUE`: keys into the scenario TOML as written, what to
//! draw for them, and applying the values to the parsed TOML before normal validation.
//!
//! Keys are dotted paths with 1-based indices, as the scenario errors name fields:
//! `controller.k1`, `vehicle[2].pos_m[3]`, and `[*]` for every element
//! (`vehicle[*].mass_kg`). A key must be written in the scenario: nothing is created, so a
//! typo is an error here rather than a silently ignored (or defaulted) field. The values
//! then go through [`crate::scenario::parse`], which names the field of any bad value.
//!
//! Draws: `LO..HI` (uniform), `N(MEAN,SIGMA)` or `~N(MEAN,SIGMA)` (normal), `A|B|C` (one of
//! the TOML values, each equally likely), or a single TOML value (a constant). Ranges and
//! normals draw floats; vary an integer key with a list. A `[*]` key draws each element
//! independently.

use std::fmt;

use thiserror::Error;
use toml::Value;

use skein_sitl::seed::Stream;

/// A bad `--vary` or `--set` argument: which one, and why.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{flag} {arg}: {reason}")]
pub struct VaryError {
    /// `--vary` or `--set`.
    pub flag: &'static str,
    pub arg: String,
    pub reason: String,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Index {
    All,
    /// 0-based (written 1-based).
    One(usize),
}

#[derive(Debug, Clone, PartialEq)]
struct Segment {
    name: String,
    indices: Vec<Index>,
}

/// What to draw for a key.
#[derive(Debug, Clone, PartialEq)]
pub enum Draw {
    Uniform {
        lo: f64,
        hi: f64,
    },
    Normal {
        mean: f64,
        sigma: f64,
    },
    /// One of these, equally likely; a single value is a constant.
    OneOf(Vec<Value>),
}

impl Draw {
    fn is_numeric(&self) -> bool {
        matches!(self, Draw::Uniform { .. } | Draw::Normal { .. })
    }

    /// One draw from `stream`.
    pub fn sample(&self, stream: &mut Stream) -> Value {
        match self {
            Draw::Uniform { lo, hi } => Value::Float(lo + (hi - lo) * stream.next_unit()),
            Draw::Normal { mean, sigma } => Value::Float(mean + sigma * stream.next_normal()),
            Draw::OneOf(values) if values.len() == 1 => values[0].clone(),
            Draw::OneOf(values) => values[stream.next_below(values.len())].clone(),
        }
    }
}

/// One `--vary` (or `--set`) argument, parsed.
#[derive(Debug, Clone, PartialEq)]
pub struct Variation {
    /// As given, for messages and the sweep's header.
    pub text: String,
    flag: &'static str,
    key: Vec<Segment>,
    pub draw: Draw,
}

/// A concrete value in the TOML: every index resolved (`vehicle[2].mass_kg`).
#[derive(Debug, Clone, PartialEq)]
pub struct Leaf {
    /// The key as written, 1-based; names the value's column and its stream.
    pub path: String,
    steps: Vec<Step>,
}

#[derive(Debug, Clone, PartialEq)]
enum Step {
    Key(String),
    /// 0-based.
    At(usize),
}

/// A leaf and what to draw for it.
#[derive(Debug, Clone, PartialEq)]
pub struct Varied {
    pub leaf: Leaf,
    pub draw: Draw,
    /// The `--vary` argument it comes from.
    pub arg: String,
    /// The original value was a float (a drawn integer is then written as a float).
    float: bool,
}

impl Varied {
    /// The value for the run seeded with `run_seed`.
    pub fn sample(&self, run_seed: u64) -> Value {
        let v = self
            .draw
            .sample(&mut Stream::for_value(run_seed, &self.leaf.path));
        match v {
            Value::Integer(i) if self.float => Value::Float(i as f64),
            v => v,
        }
    }
}

impl Variation {
    /// Parses `KEY=DRAW`; `flag` names the option in errors.
    pub fn parse(flag: &'static str, text: &str) -> Result<Self, VaryError> {
        let err = |reason: String| VaryError {
            flag,
            arg: text.to_string(),
            reason,
        };
        let (key, draw) = text
            .split_once('=')
            .ok_or_else(|| err("expected KEY=VALUE, e.g. vehicle[*].mass_kg=1.5..2.5".into()))?;
        let key = parse_key(key.trim()).map_err(err)?;
        let draw = if flag == "--set" {
            Draw::OneOf(vec![parse_literal(draw.trim())])
        } else {
            parse_draw(draw.trim()).map_err(err)?
        };
        Ok(Self {
            text: text.to_string(),
            flag,
            key,
            draw,
        })
    }

    fn err(&self, reason: impl Into<String>) -> VaryError {
        VaryError {
            flag: self.flag,
            arg: self.text.clone(),
            reason: reason.into(),
        }
    }

    /// The leaves of `root` this key names, in document order; each must exist, and a
    /// range or normal must land on numbers.
    pub fn resolve(&self, root: &Value) -> Result<Vec<Varied>, VaryError> {
        let mut found = vec![(String::new(), Vec::new(), root)];
        for seg in &self.key {
            let mut next = Vec::with_capacity(found.len());
            for (path, steps, value) in found {
                let table = value
                    .as_table()
                    .ok_or_else(|| self.err(format!("`{path}` is {}, not a table", describe(value))))?;
                let child = table.get(&seg.name).ok_or_else(|| {
                    let keys: Vec<&str> = table.keys().map(String::as_str).collect();
                    let at = if path.is_empty() {
                        "at the top level".to_string()
                    } else {
                        format!("in `{path}`")
                    };
                    self.err(format!(
                        "no key `{}` {at} (it has: {}); only keys written in the scenario can be varied",
                        seg.name,
                        keys.join(", ")
                    ))
                })?;
                let path = if path.is_empty() {
                    seg.name.clone()
                } else {
                    format!("{path}.{}", seg.name)
                };
                let mut steps = steps;
                steps.push(Step::Key(seg.name.clone()));
                let mut here = vec![(path, steps, child)];
                for index in &seg.indices {
                    let mut deeper = Vec::new();
                    for (path, steps, value) in here {
                        let items = value.as_array().ok_or_else(|| {
                            self.err(format!("`{path}` is {}, not an array", describe(value)))
                        })?;
                        let picked: Vec<usize> = match *index {
                            Index::All => (0..items.len()).collect(),
                            Index::One(k) if k < items.len() => vec![k],
                            Index::One(k) => {
                                return Err(self.err(format!(
                                    "`{path}` has {} elements; [{}] is beyond it (indices are 1-based)",
                                    items.len(),
                                    k + 1
                                )))
                            }
                        };
                        for k in picked {
                            let mut s = steps.clone();
                            s.push(Step::At(k));
                            deeper.push((format!("{path}[{}]", k + 1), s, &items[k]));
                        }
                    }
                    here = deeper;
                }
                next.extend(here);
            }
            found = next;
        }
        if found.is_empty() {
            return Err(self.err("names no value (an empty array?)"));
        }
        found
            .into_iter()
            .map(|(path, steps, value)| {
                let numeric = matches!(value, Value::Float(_) | Value::Integer(_));
                if self.draw.is_numeric() && !numeric {
                    let hint = if value.is_array() {
                        "; pick elements with [k] (1-based) or [*]"
                    } else {
                        "; vary it with a list: A|B|C"
                    };
                    return Err(self.err(format!(
                        "`{path}` is {}, and a range or normal draws numbers{hint}",
                        describe(value)
                    )));
                }
                Ok(Varied {
                    leaf: Leaf { path, steps },
                    draw: self.draw.clone(),
                    arg: self.text.clone(),
                    float: value.is_float(),
                })
            })
            .collect()
    }
}

/// The leaves of every variation, in argument order; a leaf named twice is an error.
pub fn resolve_all(root: &Value, variations: &[Variation]) -> Result<Vec<Varied>, VaryError> {
    let mut out: Vec<Varied> = Vec::new();
    for v in variations {
        for varied in v.resolve(root)? {
            if out.iter().any(|o| o.leaf.path == varied.leaf.path) {
                return Err(v.err(format!(
                    "`{}` is varied twice; give each value one draw",
                    varied.leaf.path
                )));
            }
            out.push(varied);
        }
    }
    Ok(out)
}

/// Sets `leaf` to `value` in `root` (the leaf was resolved on the same document).
pub fn apply(root: &mut Value, leaf: &Leaf, value: Value) {
    let mut at = root;
    for step in &leaf.steps {
        at = match step {
            Step::Key(k) => at.get_mut(k.as_str()),
            Step::At(i) => at.get_mut(*i),
        }
        .expect("a resolved leaf exists in its document");
    }
    *at = value;
}

/// A value as `--set` and the columns of runs.csv write it: it reads back as the same
/// TOML value (floats always with a point or exponent, so they stay floats).
pub fn literal(value: &Value) -> String {
    match value {
        Value::Float(x) => float_literal(*x),
        Value::String(s) if parse_literal(s) == *value => s.clone(),
        other => other.to_string(),
    }
}

fn float_literal(x: f64) -> String {
    if x.is_nan() {
        return "nan".into();
    }
    // Display is the shortest text that reads back as the same f64.
    let s = format!("{x}");
    if s.bytes().all(|b| b.is_ascii_digit() || b == b'-') {
        format!("{s}.0")
    } else {
        s
    }
}

/// A TOML value (`1.5`, `true`, `"paper"`, `[1, 2, 3]`), or else the text as a bare string
/// (`paper`).
pub fn parse_literal(text: &str) -> Value {
    format!("v = {text}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| Value::String(text.to_string()))
}

fn describe(value: &Value) -> String {
    match value {
        Value::String(s) => format!("a string ({s:?})"),
        Value::Integer(i) => format!("an integer ({i})"),
        Value::Float(x) => format!("a number ({x})"),
        Value::Boolean(b) => format!("a boolean ({b})"),
        Value::Datetime(d) => format!("a date-time ({d})"),
        Value::Array(a) => format!("an array of {}", a.len()),
        Value::Table(_) => "a table".into(),
    }
}

fn parse_key(text: &str) -> Result<Vec<Segment>, String> {
    if text.is_empty() {
        return Err("the key is empty".into());
    }
    text.split('.')
        .map(|part| {
            let (name, mut rest) = match part.find('[') {
                Some(at) => part.split_at(at),
                None => (part, ""),
            };
            let bare = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-';
            if name.is_empty() || !name.chars().all(bare) {
                return Err(format!(
                    "`{part}` is not a key (letters, digits, _ and -, then optional [k] or [*])"
                ));
            }
            let mut indices = Vec::new();
            while !rest.is_empty() {
                let close = rest
                    .find(']')
                    .filter(|_| rest.starts_with('['))
                    .ok_or_else(|| format!("`{part}`: expected [k] or [*]"))?;
                let inner = &rest[1..close];
                indices.push(match inner {
                    "*" => Index::All,
                    _ => match inner.parse::<usize>() {
                        Ok(k) if k >= 1 => Index::One(k - 1),
                        _ => {
                            return Err(format!(
                                "`{part}`: [{inner}] is not an index (1-based, or * for all)"
                            ))
                        }
                    },
                });
                rest = &rest[close + 1..];
            }
            Ok(Segment {
                name: name.to_string(),
                indices,
            })
        })
        .collect()
}

fn number(text: &str, what: &str) -> Result<f64, String> {
    let x: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{what} `{}` is not a number", text.trim()))?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err(format!("{what} {x} is not finite"))
    }
}

fn parse_draw(text: &str) -> Result<Draw, String> {
    if text.is_empty() {
        return Err("nothing to draw: give LO..HI, N(MEAN,SIGMA) or A|B|C".into());
    }
    let normal = text
        .strip_prefix("~N(")
        .or_else(|| text.strip_prefix("N("))
        .and_then(|t| t.strip_suffix(')'));
    if let Some(args) = normal {
        let (mean, sigma) = args
            .split_once(',')
            .ok_or("a normal is N(MEAN,SIGMA), e.g. N(20,0.5)")?;
        let (mean, sigma) = (number(mean, "the mean")?, number(sigma, "sigma")?);
        if sigma < 0.0 {
            return Err(format!("sigma {sigma} must be ≥ 0"));
        }
        return Ok(Draw::Normal { mean, sigma });
    }
    if let Some((lo, hi)) = text.split_once("..") {
        let (lo, hi) = (number(lo, "the low end")?, number(hi, "the high end")?);
        if lo > hi {
            return Err(format!("the range {lo}..{hi} is empty (low end above high end)"));
        }
        return Ok(Draw::Uniform { lo, hi });
    }
    let values: Vec<Value> = text.split('|').map(|t| parse_literal(t.trim())).collect();
    if text.split('|').any(|t| t.trim().is_empty()) {
        return Err("a list A|B|C has an empty entry".into());
    }
    Ok(Draw::OneOf(values))
}

impl fmt::Display for Leaf {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doc() -> Value {
        r#"
            [scenario]
            seed = 1
            [controller]
            k1 = 0.2
            variant = "compensated"
            [[vehicle]]
            mass_kg = 1.5
            pos_m = [1.0, 2.0, 3.0]
            [[vehicle]]
            mass_kg = 2.0
            pos_m = [4.0, 5.0, 6.0]
        "#
        .parse::<toml::Table>()
        .map(Value::Table)
        .unwrap()
    }

    fn vary(text: &str) -> Variation {
        Variation::parse("--vary", text).unwrap()
    }

    fn paths(v: &[Varied]) -> Vec<&str> {
        v.iter().map(|v| v.leaf.path.as_str()).collect()
    }

    #[test]
    fn draws_parse_as_ranges_normals_and_lists() {
        assert_eq!(vary("a=18..22").draw, Draw::Uniform { lo: 18.0, hi: 22.0 });
        assert_eq!(vary("a=-10..-2.5").draw, Draw::Uniform { lo: -10.0, hi: -2.5 });
        assert_eq!(vary("a=1.5..2.5").draw, Draw::Uniform { lo: 1.5, hi: 2.5 });
        assert_eq!(
            vary("a=~N(20,0.5)").draw,
            Draw::Normal {
                mean: 20.0,
                sigma: 0.5
            }
        );
        assert_eq!(
            vary("a=N(-1, 2)").draw,
            Draw::Normal {
                mean: -1.0,
                sigma: 2.0
            }
        );
        assert_eq!(
            vary("a=paper|none|\"x y\"").draw,
            Draw::OneOf(vec!["paper".into(), "none".into(), "x y".into()])
        );
        assert_eq!(
            vary("a=true|1|2.5").draw,
            Draw::OneOf(vec![Value::Boolean(true), Value::Integer(1), Value::Float(2.5)])
        );
        for bad in [
            "a",
            "=1..2",
            "a=",
            "a=3..1",
            "a=x..2",
            "a=N(1)",
            "a=N(1,-1)",
            "a=1||2",
            "a=nan..1",
        ] {
            assert!(Variation::parse("--vary", bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn keys_parse_with_one_based_indices_and_wildcards() {
        let v = vary("vehicle[*].pos_m[3]=0..1");
        assert_eq!(
            v.key,
            vec![
                Segment {
                    name: "vehicle".into(),
                    indices: vec![Index::All]
                },
                Segment {
                    name: "pos_m".into(),
                    indices: vec![Index::One(2)]
                },
            ]
        );
        for bad in ["a[0]=1", "a[x]=1", "a[1=1", "a.=1", "a b=1", "a]1[=1"] {
            assert!(Variation::parse("--vary", bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn keys_resolve_to_existing_leaves_only() {
        let d = doc();
        assert_eq!(
            paths(&vary("vehicle[*].mass_kg=1..2").resolve(&d).unwrap()),
            ["vehicle[1].mass_kg", "vehicle[2].mass_kg"]
        );
        assert_eq!(
            paths(&vary("vehicle[2].pos_m[*]=0..1").resolve(&d).unwrap()),
            [
                "vehicle[2].pos_m[1]",
                "vehicle[2].pos_m[2]",
                "vehicle[2].pos_m[3]"
            ]
        );
        let e = vary("vehicle[*].mas_kg=1..2").resolve(&d).unwrap_err();
        assert!(
            e.to_string().contains("no key `mas_kg` in `vehicle[1]`") && e.to_string().contains("mass_kg"),
            "{e}"
        );
        let e = vary("controler.k1=1..2").resolve(&d).unwrap_err();
        assert!(e.to_string().contains("at the top level"), "{e}");
        let e = vary("vehicle[3].mass_kg=1..2").resolve(&d).unwrap_err();
        assert!(e.to_string().contains("has 2 elements"), "{e}");
        let e = vary("controller.variant=1..2").resolve(&d).unwrap_err();
        assert!(e.to_string().contains("A|B|C"), "{e}");
        let e = vary("vehicle[1].pos_m=1..2").resolve(&d).unwrap_err();
        assert!(e.to_string().contains("[*]"), "{e}");
        let e = resolve_all(
            &d,
            &[vary("vehicle[*].mass_kg=1..2"), vary("vehicle[2].mass_kg=3..4")],
        )
        .unwrap_err();
        assert!(e.to_string().contains("varied twice"), "{e}");
    }

    #[test]
    fn sampling_is_deterministic_per_seed_and_stays_in_range() {
        let d = doc();
        let leaves = vary("vehicle[*].mass_kg=18..22").resolve(&d).unwrap();
        let a: Vec<Value> = leaves.iter().map(|l| l.sample(9)).collect();
        let b: Vec<Value> = leaves.iter().map(|l| l.sample(9)).collect();
        assert_eq!(a, b);
        assert_ne!(a[0], a[1], "elements draw independently");
        for seed in 0..200 {
            let x = leaves[0].sample(seed).as_float().unwrap();
            assert!((18.0..=22.0).contains(&x));
        }
        // An integer drawn for a float key stays a float.
        let k = vary("controller.k1=1|2").resolve(&d).unwrap();
        assert!(k[0].sample(3).is_float());
    }

    #[test]
    fn apply_sets_only_the_leaf() {
        let mut d = doc();
        let leaves = vary("vehicle[2].pos_m[3]=0..1").resolve(&d).unwrap();
        apply(&mut d, &leaves[0].leaf, Value::Float(0.25));
        assert_eq!(d["vehicle"][1]["pos_m"][2].as_float(), Some(0.25));
        assert_eq!(d["vehicle"][1]["pos_m"][1].as_float(), Some(5.0));
        assert_eq!(d["vehicle"][0]["pos_m"][2].as_float(), Some(3.0));
    }

    #[test]
    fn literals_read_back_as_the_same_value() {
        for x in [20.0, 0.1, -3.25, 1e300, 1e-300, 19.837_261_553_001_12, -0.0] {
            let v = Value::Float(x);
            let back = parse_literal(&literal(&v));
            assert_eq!(
                back.as_float().map(f64::to_bits),
                Some(x.to_bits()),
                "{}",
                literal(&v)
            );
        }
        for v in [
            Value::String("paper".into()),
            Value::String("true".into()),
            Value::String("a b".into()),
            Value::Boolean(false),
            Value::Integer(7),
        ] {
            assert_eq!(parse_literal(&literal(&v)), v, "{}", literal(&v));
        }
        assert_eq!(literal(&Value::String("paper".into())), "paper");
        assert_eq!(literal(&Value::Float(20.0)), "20.0");
    }
}
