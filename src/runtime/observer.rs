//! What the observer-based controller (thesis §5.2) is built from at start: the line's model
//! realised mode by mode, and the gains — from `[control.observer] design_file`, checked against
//! the realised modes, or, without a file, the steady-state Kalman gain of the line's model
//! (DARE, Q = I, R = 1; milliseconds, where the eigenstructure search of `filmcd design
//! observer` takes seconds to minutes and would hold up every start; docs/observer.md).

use std::sync::Arc;
use std::time::Instant;

use filmcd_core::control::observer::{
    DesignSettings, EigenRegion, ObserverFile, design_modal, kalman_modal,
};
use filmcd_core::control::{ControlModel, ObserverModel};
use filmcd_core::model::{ModalModel, ModeSelection};

use crate::config::ControlConfig;
use crate::tasks::solver::ObserverRecipe;

/// The design settings `filmcd design observer` and the demo use on a line: the default search,
/// with every observer eigenvalue in [0.6, 0.95] instead of [−0.5, 0.95]. J₁ alone favours fast
/// observers (eigenvalues near 0), whose steady-state gain h = C(I − A)⁻¹K is large; the
/// disturbance estimate then passes the gauge profile's noise at up to (1 + h) times the IMC's.
/// On the demo line (49 zones, seed 1, 900 s, lockstep) the true CD 2σ came to 2.49 × the optimum
/// with the default region, 1.07 × from 0.4, 1.017 × from 0.6, 1.04 × from 0.7, 1.25 × from 0.8
/// (BENCHMARKS.md).
pub fn line_design_settings() -> DesignSettings {
    DesignSettings {
        region: EigenRegion { lo: 0.6, hi: 0.95 },
        ..DesignSettings::default()
    }
}

/// The observer's model of the line: the realisation of the controllers' Eq. 5.1 model with
/// every spatial mode kept (with K = 0 the observer is then the IMC on the same model).
pub fn line_observer_model(model: &ControlModel) -> Result<ObserverModel, String> {
    ModalModel::realise(model, ModeSelection::Count(model.zones))
        .map(|m| m.observer_model())
        .map_err(|e| format!("realising the controllers' model mode by mode: {e}"))
}

/// The observer file of a design on `model` (`source` names where the model came from).
pub fn design(
    model: &ControlModel,
    source: &str,
    settings: &DesignSettings,
    beta: f64,
) -> Result<ObserverFile, String> {
    let om = line_observer_model(model)?;
    let designed = design_modal(&om, settings).map_err(|e| format!("observer design: {e}"))?;
    let kalman = kalman_modal(&om)
        .ok_or("observer design: the Kalman baseline (DARE) did not converge for a mode")?;
    Ok(ObserverFile::new(
        model, source, &designed, &kalman, settings, beta,
    ))
}

/// The observer's recipe for this line. Errors in a design file name the file and its key.
pub fn recipe(c: &ControlConfig) -> Result<ObserverRecipe, String> {
    let om = line_observer_model(&c.model)?;
    let (file, beta) = match (&c.observer.design, &c.observer.design_file) {
        (Some(d), Some(path)) => {
            let gains = d
                .gains(&om)
                .map_err(|e| crate::config::observer::in_file(path, e).to_string())?;
            (gains, d.beta())
        }
        _ => {
            let t = Instant::now();
            let kalman = kalman_modal(&om).ok_or(
                "observer: the Kalman gain (DARE) of the line's model did not converge for a mode",
            )?;
            tracing::info!(
                modes = om.modes.len(),
                j1 = kalman.j1(),
                took_s = t.elapsed().as_secs_f64(),
                "no control.observer.design_file: the observer runs the Kalman gain of the line's \
                 model (design a better one with `filmcd design observer`)"
            );
            let gains = kalman.modes.into_iter().map(|d| d.gain).collect();
            (gains, c.imc.filter_beta)
        }
    };
    Ok(ObserverRecipe {
        model: Arc::new(om),
        gains: Arc::new(file),
        beta,
    })
}
