//! Product recipes (grades; docs/operations.md): one TOML file each in `[recipes] dir`, read and
//! validated with the rest of the config at start, so loading one on the line is a table lookup
//! that cannot fail on a file. A recipe holds the controller, the operating setpoint limits, the
//! target profile (flat, edge-shaped, or lane by lane), and what the controllers run on for the
//! grade: its model file, speed schedule, tuning and operating mean.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::schedule::RawSchedule;
use super::writer::SetpointLimits;
use super::{ConfigError, FieldError, check, parse_toml};
use filmcd_core::control::{
    ControlModel, ControllerKind, ImcTuning, IndustrialTuning, ModelSchedule,
};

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
    /// The grade's controller model (`filmcd ident bump --out`, or a model measured on a line
    /// model with `zones`/`lanes` on top); relative to the recipe's folder.
    model_file: Option<String>,
    /// The IMC's operating mean of the automatic zones, % (without `[imc]`).
    operating_mean_pct: Option<f64>,
    industrial: Option<IndustrialTuning>,
    imc: Option<ImcTuning>,
    /// The grade's speed schedule of its model (as `[control.schedule]`).
    schedule: Option<RawSchedule>,
    /// The grade's line speed as the line PLC reports it, m/min: loading the recipe is a grade
    /// change (the loop opens, and closes again at this speed).
    line_speed_m_min: Option<f64>,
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
    /// What the controllers run on for this grade; `None` keeps the line's.
    pub controllers: GradeControllers,
    /// The grade's line speed, m/min: loading the recipe is a grade change — the loop opens and
    /// closes again only once the line runs steadily at this speed (docs/operations.md).
    /// `None`: applied in the running loop.
    pub line_speed_m_min: Option<f64>,
}

/// A grade's controller settings, each `None` where the line's config stands.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GradeControllers {
    /// From the recipe's model file.
    pub model: Option<ControlModel>,
    pub industrial: Option<IndustrialTuning>,
    pub imc: Option<ImcTuning>,
    /// The IMC's operating mean, % (`operating_mean_pct`, or `[imc]`'s).
    pub operating_mean_pct: Option<f64>,
    pub schedule: Option<ModelSchedule>,
}

impl GradeControllers {
    /// Whether the recipe changes nothing of the controllers.
    pub fn is_line_default(&self) -> bool {
        *self == Self::default()
    }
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
    zones: usize,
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
        let r = load_one(&f, zones, lanes, hard)?;
        if out.iter().any(|o| o.name == r.name) {
            return Err(FieldError::new("name", format!("{:?} is used twice", r.name)).in_file(&f));
        }
        out.push(r);
    }
    Ok(out)
}

fn load_one(
    path: &Path,
    zones: usize,
    lanes: usize,
    hard: SetpointLimits,
) -> Result<Recipe, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
        file: path.to_path_buf(),
        key: String::new(),
        reason: format!("cannot read: {e}"),
    })?;
    let raw: RawRecipe = parse_toml(path, &text)?;
    let model = match &raw.model_file {
        Some(name) => Some(model_file(path, name, zones, lanes)?),
        None => None,
    };
    validate(raw, path, Size { zones, lanes }, hard, model).map_err(|e| e.in_file(path))
}

/// The line's size a recipe is checked against.
#[derive(Debug, Clone, Copy)]
struct Size {
    zones: usize,
    lanes: usize,
}

/// The recipe's model file: `[control.model]` and `[lanemap] zone_centre_lanes` as `filmcd
/// ident bump` writes them; `zones`/`lanes` on top (a model measured on a line model, as
/// runtime-config/model-fp-sc1.toml) must be the line's. Errors name the model file.
fn model_file(
    recipe: &Path,
    name: &str,
    zones: usize,
    lanes: usize,
) -> Result<ControlModel, ConfigError> {
    let file = recipe.parent().unwrap_or(Path::new(".")).join(name);
    let in_model = |key: &str, reason: String| ConfigError {
        file: file.clone(),
        key: key.into(),
        reason,
    };
    let text = std::fs::read_to_string(&file).map_err(|e| ConfigError {
        file: recipe.to_path_buf(),
        key: "model_file".into(),
        reason: format!("cannot read {}: {e}", file.display()),
    })?;
    let mut table: toml::Table = parse_toml(&file, &text)?;
    for (key, want) in [("zones", zones), ("lanes", lanes)] {
        if let Some(v) = table.remove(key)
            && v.as_integer() != Some(want as i64)
        {
            return Err(in_model(key, format!("the line has {want}, the model {v}")));
        }
    }
    let rest = toml::to_string(&table).map_err(|e| in_model("", e.to_string()))?;
    let m = super::control_model::parse_control_model(&file, &rest)?;
    if let Some(id) = &m.ident
        && (id.zones, id.lanes) != (zones, lanes)
    {
        return Err(in_model(
            "ident.zones",
            format!(
                "identified on {} zones × {} lanes, the line has {zones} × {lanes}",
                id.zones, id.lanes
            ),
        ));
    }
    let s = m.control.model;
    let delay = check::int_in_range("control.model.delay", s.delay, 1, 1000)
        .map_err(|e| e.in_file(&file))? as usize;
    let model = ControlModel {
        zones,
        lanes,
        kp: s.kp,
        sigma2: s.sigma2,
        lanes_per_zone: s.lanes_per_zone,
        centre_offset: s.centre_offset,
        alpha: s.alpha,
        delay,
        zone_centres: m.lanemap.map(|l| l.zone_centre_lanes),
    };
    model
        .validate()
        .map_err(|e| in_model("control.model", e.to_string()))?;
    if let Some(c) = &model.zone_centres {
        let ok = c.len() == zones
            && c.windows(2).all(|w| w[1] > w[0])
            && c.iter().all(|v| v.is_finite());
        if !ok {
            return Err(in_model(
                "lanemap.zone_centre_lanes",
                format!("needs {zones} finite, increasing centres"),
            ));
        }
    }
    Ok(model)
}

fn validate(
    raw: RawRecipe,
    path: &Path,
    size: Size,
    hard: SetpointLimits,
    model: Option<ControlModel>,
) -> Result<Recipe, FieldError> {
    let Size { zones, lanes } = size;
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
    let controllers = grade_controllers(&raw, zones, lanes, &limits, model)?;
    if let Some(v) = raw.line_speed_m_min
        && !(v.is_finite() && v > 0.0 && v <= 10_000.0)
    {
        return Err(FieldError::new(
            "line_speed_m_min",
            format!("must be a speed in (0, 10000] m/min, got {v}"),
        ));
    }
    Ok(Recipe {
        name,
        description: raw.description,
        file: path.to_path_buf(),
        controller: raw.controller,
        limits,
        target_pct,
        controllers,
        line_speed_m_min: raw.line_speed_m_min,
    })
}

/// The grade's tuning, operating mean and schedule, checked as `[control]`'s are.
fn grade_controllers(
    raw: &RawRecipe,
    zones: usize,
    lanes: usize,
    limits: &SetpointLimits,
    model: Option<ControlModel>,
) -> Result<GradeControllers, FieldError> {
    let prefixed = |section: &str| {
        let section = section.to_string();
        move |e: filmcd_core::control::ConfigError| {
            let text = e.to_string();
            let reason = text.split_once(": ").map_or(text.as_str(), |(_, r)| r);
            FieldError::new(section.clone(), reason.to_string())
        }
    };
    if let Some(t) = &raw.industrial {
        t.validate().map_err(prefixed("industrial"))?;
    }
    if let Some(t) = &raw.imc {
        t.validate().map_err(prefixed("imc"))?;
    }
    if raw.imc.is_some() && raw.operating_mean_pct.is_some() {
        return Err(FieldError::new(
            "operating_mean_pct",
            "is set by [imc] operating_mean_pct; write it in one place",
        ));
    }
    let mean = raw
        .operating_mean_pct
        .or(raw.imc.map(|t| t.operating_mean_pct));
    if let Some(m) = mean
        && !(m.is_finite() && m >= limits.min_pct && m <= limits.max_pct)
    {
        return Err(FieldError::new(
            if raw.imc.is_some() {
                "imc.operating_mean_pct"
            } else {
                "operating_mean_pct"
            },
            format!(
                "must lie within the recipe's setpoint limits {}–{} %, got {m}",
                limits.min_pct, limits.max_pct
            ),
        ));
    }
    let schedule = match &raw.schedule {
        Some(s) => super::schedule::validate(s, zones, lanes, "schedule")?,
        None => None,
    };
    Ok(GradeControllers {
        model,
        industrial: raw.industrial,
        imc: raw.imc,
        operating_mean_pct: mean,
        schedule,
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
        let size = Size {
            zones: 4,
            lanes: 20,
        };
        validate(
            raw,
            path,
            size,
            SetpointLimits::new("x", 5.0, 95.0).unwrap(),
            None,
        )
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
            ("name = \"x\"\nline_speed_m_min = nan\n", "line_speed_m_min"),
            ("name = \"x\"\nline_speed_m_min = 0.0\n", "line_speed_m_min"),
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

    #[test]
    fn a_grade_holds_its_tuning_operating_mean_and_schedule() {
        let r = parse(
            "name = \"g\"\nsetpoint_min_pct = 20.0\nsetpoint_max_pct = 80.0\n\
             operating_mean_pct = 45.0\n\
             [industrial]\nk = 0.1\nbeta = 0.7\ngamma = 0.05\nmu = 0.02\n\
             [schedule]\npoints = [\
             { speed_m_min = 40.0, delay = 5, zone_centre_lanes = [2.0, 7.0, 12.0, 17.0] },\
             { speed_m_min = 50.0, delay = 4, zone_centre_lanes = [2.5, 7.0, 12.0, 16.5] }]\n",
        )
        .unwrap();
        let c = &r.controllers;
        assert_eq!(c.industrial.map(|t| t.k), Some(0.1));
        assert_eq!(c.operating_mean_pct, Some(45.0));
        assert_eq!(c.schedule.as_ref().map(|s| s.points().len()), Some(2));
        assert!(c.model.is_none() && c.imc.is_none() && !c.is_line_default());
        assert!(
            parse("name = \"f\"\n")
                .unwrap()
                .controllers
                .is_line_default()
        );
    }

    #[test]
    fn a_grades_errors_name_the_key() {
        let imc = "[imc]\noperating_mean_pct = 50.0\nmax_move_pct = 5.0\nfilter_beta = 0.9\n\
                   max_iter = 100\ntime_limit_ms = 200.0\n";
        let cases = [
            (
                "name = \"x\"\nsetpoint_max_pct = 60.0\noperating_mean_pct = 70.0\n".to_string(),
                "operating_mean_pct",
            ),
            (
                format!("name = \"x\"\noperating_mean_pct = 50.0\n{imc}"),
                "operating_mean_pct",
            ),
            (
                format!("name = \"x\"\nsetpoint_max_pct = 40.0\n{imc}"),
                "imc.operating_mean_pct",
            ),
            (
                "name = \"x\"\n[industrial]\nk = -1.0\nbeta = 0.7\ngamma = 0.05\nmu = 0.02\n"
                    .to_string(),
                "industrial",
            ),
            (
                "name = \"x\"\n[schedule]\npoints = [{ speed_m_min = 40.0, delay = 5, \
                 zone_centre_lanes = [2.0, 7.0, 12.0, 17.0] }]\n"
                    .to_string(),
                "schedule.points",
            ),
        ];
        for (text, key) in cases {
            let e = parse(&text).unwrap_err();
            assert_eq!(e.key, key, "{text}: {e:?}");
        }
    }

    #[test]
    fn a_grades_model_file_is_read_from_the_recipes_folder_and_checked_against_the_line() {
        let dir = std::env::temp_dir().join(format!("recipe-model-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let model = |zones: usize| {
            format!(
                "zones = {zones}\nlanes = 20\n[control.model]\nkp = 0.15\nsigma2 = 5.5\n\
                 lanes_per_zone = 5.0\ncentre_offset = -2.0\nalpha = 0.9\ndelay = 5\n\
                 [lanemap]\nzone_centre_lanes = [1.5, 7.0, 12.0, 17.5]\n"
            )
        };
        std::fs::write(dir.join("m.toml"), model(4)).unwrap();
        std::fs::write(dir.join("wrong.toml"), model(5)).unwrap();
        let recipe = dir.join("r.toml");
        let hard = SetpointLimits::new("x", 5.0, 95.0).unwrap();
        std::fs::write(&recipe, "name = \"g\"\nmodel_file = \"m.toml\"\n").unwrap();
        let r = load_one(&recipe, 4, 20, hard);
        std::fs::write(&recipe, "name = \"g\"\nmodel_file = \"wrong.toml\"\n").unwrap();
        let wrong = load_one(&recipe, 4, 20, hard);
        std::fs::write(&recipe, "name = \"g\"\nmodel_file = \"gone.toml\"\n").unwrap();
        let gone = load_one(&recipe, 4, 20, hard);
        let _ = std::fs::remove_dir_all(&dir);
        let m = r.unwrap().controllers.model.unwrap();
        assert_eq!((m.delay, m.alpha), (5, 0.9));
        assert_eq!(m.zone_centres, Some(vec![1.5, 7.0, 12.0, 17.5]));
        let e = wrong.unwrap_err();
        assert_eq!(
            (e.file.file_name().unwrap(), e.key.as_str()),
            ("wrong.toml".as_ref(), "zones")
        );
        let e = gone.unwrap_err();
        assert_eq!(
            (e.file.file_name().unwrap(), e.key.as_str()),
            ("r.toml".as_ref(), "model_file")
        );
    }
}
