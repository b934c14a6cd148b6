//! Product recipes (grades; docs/operations.md): one TOML file each in `[recipes] dir`, read and
//! validated with the rest of the config at start, so loading one on the line is a table lookup
//! that cannot fail on a file. A recipe holds the controller, the operating setpoint limits and
//! the target profile (flat, edge-shaped, or lane by lane).

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::writer::SetpointLimits;
use super::{ConfigError, FieldError, check, parse_toml};
use filmcd_core::control::ControllerKind;

/// Most recipes a line keeps (a recipe's index travels in an operator command).
pub const MAX_RECIPES: usize = 64;
/// Largest target deviation at any lane, % of the mean.
pub const MAX_TARGET_PCT: f64 = 10.0;

/// `[recipes]` of line.toml.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawRecipes {
    /// The folder of recipe files (`*.toml`); empty = no recipes.
    pub dir: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRecipe {
    name: String,
    #[serde(default)]
    description: String,
    controller: Option<ControllerKind>,
    setpoint_min_pct: Option<f64>,
    setpoint_max_pct: Option<f64>,
    #[serde(default)]
    target: RawTarget,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTarget {
    #[serde(default = "flat")]
    shape: String,
    edge_pct: Option<f64>,
    edge_lanes: Option<f64>,
    lanes: Option<Vec<f64>>,
}

impl Default for RawTarget {
    fn default() -> Self {
        Self {
            shape: flat(),
            edge_pct: None,
            edge_lanes: None,
            lanes: None,
        }
    }
}

fn flat() -> String {
    "flat".into()
}

/// A validated recipe.
#[derive(Debug, Clone, PartialEq)]
pub struct Recipe {
    pub name: String,
    pub description: String,
    pub file: PathBuf,
    /// The controller it closes the loop with; `None` keeps the one in force.
    pub controller: Option<ControllerKind>,
    /// Operating setpoint limits, within the writer's hard limits.
    pub limits: SetpointLimits,
    /// The lane profile to hold, % deviation from the mean per lane; mean zero.
    pub target_pct: Vec<f64>,
}

impl Recipe {
    /// The target shape in a word, for the views.
    pub fn flat(&self) -> bool {
        self.target_pct.iter().all(|&v| v == 0.0)
    }
}

/// Reads every `*.toml` in the folder, sorted by file name; `dir` empty = none.
pub fn load(
    raw: &RawRecipes,
    lanes: usize,
    hard: SetpointLimits,
) -> Result<Vec<Recipe>, ConfigError> {
    if raw.dir.trim().is_empty() {
        return Ok(Vec::new());
    }
    let dir = Path::new(&raw.dir);
    let entries = std::fs::read_dir(dir).map_err(|e| ConfigError {
        file: dir.to_path_buf(),
        key: "recipes.dir".into(),
        reason: format!("cannot read the recipe folder: {e}"),
    })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    if files.len() > MAX_RECIPES {
        return Err(ConfigError {
            file: dir.to_path_buf(),
            key: "recipes.dir".into(),
            reason: format!("{} recipes, at most {MAX_RECIPES}", files.len()),
        });
    }
    let mut out: Vec<Recipe> = Vec::with_capacity(files.len());
    for f in files {
        let r = load_one(&f, lanes, hard)?;
        if out.iter().any(|o| o.name == r.name) {
            return Err(FieldError::new("name", format!("{:?} is used twice", r.name)).in_file(&f));
        }
        out.push(r);
    }
    Ok(out)
}

fn load_one(path: &Path, lanes: usize, hard: SetpointLimits) -> Result<Recipe, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
        file: path.to_path_buf(),
        key: String::new(),
        reason: format!("cannot read: {e}"),
    })?;
    let raw: RawRecipe = parse_toml(path, &text)?;
    validate(raw, path, lanes, hard).map_err(|e| e.in_file(path))
}

fn validate(
    raw: RawRecipe,
    path: &Path,
    lanes: usize,
    hard: SetpointLimits,
) -> Result<Recipe, FieldError> {
    let name = raw.name.trim().to_string();
    if name.is_empty()
        || name.len() > 32
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(FieldError::new(
            "name",
            format!(
                "must be 1–32 characters of [A-Za-z0-9_-], got {:?}",
                raw.name
            ),
        ));
    }
    let limits = SetpointLimits::new(
        "setpoint_min_pct",
        raw.setpoint_min_pct.unwrap_or(hard.min_pct),
        raw.setpoint_max_pct.unwrap_or(hard.max_pct),
    )?;
    if !hard.contains_range(&limits) {
        return Err(FieldError::new(
            "setpoint_min_pct",
            format!(
                "{}–{} % must lie within the writer's hard limits {}–{} %",
                limits.min_pct, limits.max_pct, hard.min_pct, hard.max_pct
            ),
        ));
    }
    let target_pct = target(&raw.target, lanes)?;
    Ok(Recipe {
        name,
        description: raw.description,
        file: path.to_path_buf(),
        controller: raw.controller,
        limits,
        target_pct,
    })
}

/// The target lane profile, its mean removed (the profile is a deviation from the mean).
fn target(t: &RawTarget, lanes: usize) -> Result<Vec<f64>, FieldError> {
    let unused = |key: &str, set: bool| {
        if set {
            Err(FieldError::new(
                format!("target.{key}"),
                format!("not used by shape {:?}", t.shape),
            ))
        } else {
            Ok(())
        }
    };
    let mut v = match t.shape.as_str() {
        "flat" => {
            unused("edge_pct", t.edge_pct.is_some())?;
            unused("edge_lanes", t.edge_lanes.is_some())?;
            unused("lanes", t.lanes.is_some())?;
            vec![0.0; lanes]
        }
        "edges" => {
            unused("lanes", t.lanes.is_some())?;
            let pct = t.edge_pct.ok_or_else(|| {
                FieldError::new("target.edge_pct", "required for shape \"edges\"")
            })?;
            let pct = check::in_range("target.edge_pct", pct, -MAX_TARGET_PCT, MAX_TARGET_PCT)?;
            let width = t.edge_lanes.ok_or_else(|| {
                FieldError::new("target.edge_lanes", "required for shape \"edges\"")
            })?;
            let width = check::in_range("target.edge_lanes", width, 0.5, 1000.0)?;
            // Each edge's deviation decays with the distance from it (e-folding `width` lanes).
            (0..lanes)
                .map(|i| {
                    let d = i.min(lanes - 1 - i) as f64;
                    pct * (-d / width).exp()
                })
                .collect()
        }
        "lanes" => {
            unused("edge_pct", t.edge_pct.is_some())?;
            unused("edge_lanes", t.edge_lanes.is_some())?;
            let v = t
                .lanes
                .clone()
                .ok_or_else(|| FieldError::new("target.lanes", "required for shape \"lanes\""))?;
            if v.len() != lanes {
                return Err(FieldError::new(
                    "target.lanes",
                    format!("needs one value per lane ({lanes}), got {}", v.len()),
                ));
            }
            if let Some((i, x)) = v
                .iter()
                .enumerate()
                .find(|(_, x)| !(x.is_finite() && x.abs() <= MAX_TARGET_PCT))
            {
                return Err(FieldError::new(
                    format!("target.lanes[{i}]"),
                    format!("must be a number in [-{MAX_TARGET_PCT}, {MAX_TARGET_PCT}] %, got {x}"),
                ));
            }
            v
        }
        other => {
            return Err(FieldError::new(
                "target.shape",
                format!("must be \"flat\", \"edges\" or \"lanes\", got {other:?}"),
            ));
        }
    };
    let mean = v.iter().sum::<f64>() / lanes.max(1) as f64;
    v.iter_mut().for_each(|x| *x -= mean);
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Recipe, ConfigError> {
        let path = Path::new("r.toml");
        let raw: RawRecipe = parse_toml(path, text)?;
        validate(raw, path, 20, SetpointLimits::new("x", 5.0, 95.0).unwrap())
            .map_err(|e| e.in_file(path))
    }

    #[test]
    fn an_edge_target_is_thinner_at_both_edges_with_its_mean_removed() {
        let r = parse(
            "name = \"edge\"\ncontroller = \"imc\"\nsetpoint_min_pct = 10.0\n\
             [target]\nshape = \"edges\"\nedge_pct = -1.0\nedge_lanes = 2.0\n",
        )
        .unwrap();
        assert_eq!(r.controller, Some(ControllerKind::Imc));
        assert_eq!((r.limits.min_pct, r.limits.max_pct), (10.0, 95.0));
        let t = &r.target_pct;
        assert!(t.iter().sum::<f64>().abs() < 1e-12);
        assert!(t[0] < t[5] && t[19] < t[14] && (t[0] - t[19]).abs() < 1e-12);
        assert!(!r.flat() && parse("name = \"f\"\n").unwrap().flat());
    }

    #[test]
    fn errors_name_the_key() {
        let cases = [
            ("name = \"a b\"\n", "name"),
            (
                "name = \"x\"\nsetpoint_max_pct = 99.0\n",
                "setpoint_min_pct",
            ),
            ("name = \"x\"\nsetpoint_min_pct = nan\n", "setpoint_min_pct"),
            ("name = \"x\"\n[target]\nshape = \"wavy\"\n", "target.shape"),
            (
                "name = \"x\"\n[target]\nshape = \"edges\"\nedge_lanes = 2.0\n",
                "target.edge_pct",
            ),
            (
                "name = \"x\"\n[target]\nshape = \"edges\"\nedge_pct = 20.0\nedge_lanes = 2.0\n",
                "target.edge_pct",
            ),
            (
                "name = \"x\"\n[target]\nshape = \"lanes\"\nlanes = [1.0]\n",
                "target.lanes",
            ),
            (
                "name = \"x\"\n[target]\nedge_pct = 1.0\n",
                "target.edge_pct",
            ),
            ("name = \"x\"\ncontroller = \"pid\"\n", "controller"),
            ("name = \"x\"\nspeed = 3\n", ""),
        ];
        for (text, key) in cases {
            let e = parse(text).unwrap_err();
            assert!(
                e.key == key || (key.is_empty() && e.reason.contains("speed")),
                "{text}: {e:?}"
            );
        }
        let mut lanes = vec![0.0; 20];
        lanes[3] = f64::INFINITY;
        let text = format!("name = \"x\"\n[target]\nshape = \"lanes\"\nlanes = {lanes:?}\n");
        let e = parse(&text).unwrap_err();
        assert_eq!(e.key, "target.lanes[3]", "{e:?}");
    }
}
