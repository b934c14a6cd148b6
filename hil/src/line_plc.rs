//! The line PLC on the plant's CAN hub: every `period_s` (wall seconds, as the runtime's timeout
//! sees them) it sends the line's status message (`core::wire::line_plc`): speed, draw, running,
//! sheet break, gauge on sheet, an alive counter. The plant config's `[line_plc]` turns it on;
//! scenarios stop the line, break the sheet, park the gauge, ramp the speed or silence the PLC.

use filmcd_core::wire::can::CanFrame;
use filmcd_core::wire::line_plc::{LinePlc, LineStatus};
use serde::Deserialize;

/// `[line_plc]` of the plant config as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinePlcConfigRaw {
    /// Send the status message (off: the line has no PLC on this bus).
    pub enabled: bool,
    /// CANopen node id (the message is its TPDO1, COB-ID 0x180 + id).
    pub node_id: i64,
    /// Wall seconds between two messages.
    pub period_s: f64,
    /// Line speed at the gauge at nominal fast-nip speed, m/min.
    pub speed_m_min: f64,
    /// Draw ratio reported (fast-nip / slow-nip speed); 0 = the PLC has none.
    pub draw: f64,
}

impl Default for LinePlcConfigRaw {
    fn default() -> Self {
        Self {
            enabled: false,
            node_id: 112,
            period_s: 0.1,
            speed_m_min: 150.0,
            draw: 0.0,
        }
    }
}

/// Validated PLC settings (period in process seconds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinePlcConfig {
    pub plc: LinePlc,
    pub period_s: f64,
    pub speed_m_min: f64,
    pub draw: Option<f64>,
}

impl LinePlcConfigRaw {
    /// `None` when off; `scale` turns the wall period into process seconds.
    pub fn validate(&self, scale: f64) -> Result<Option<LinePlcConfig>, (String, String)> {
        if !self.enabled {
            return Ok(None);
        }
        let key = |k: &str| format!("line_plc.{k}");
        let plc = u8::try_from(self.node_id)
            .ok()
            .and_then(|n| LinePlc::new(n).ok())
            .ok_or_else(|| {
                (
                    key("node_id"),
                    format!("must be 1..=127, got {}", self.node_id),
                )
            })?;
        if !(self.period_s.is_finite() && self.period_s > 0.0 && self.period_s <= 10.0) {
            let v = self.period_s;
            return Err((key("period_s"), format!("must be in (0, 10], got {v}")));
        }
        if !(self.speed_m_min.is_finite() && self.speed_m_min > 0.0 && self.speed_m_min < 6000.0) {
            let v = self.speed_m_min;
            return Err((key("speed_m_min"), format!("must be in (0, 6000), got {v}")));
        }
        if !(self.draw.is_finite() && (0.0..60.0).contains(&self.draw)) {
            let v = self.draw;
            return Err((key("draw"), format!("must be in [0, 60), got {v}")));
        }
        Ok(Some(LinePlcConfig {
            plc,
            period_s: self.period_s * scale,
            speed_m_min: self.speed_m_min,
            draw: (self.draw > 0.0).then_some(self.draw),
        }))
    }
}

/// What the line does now, as the scenario has it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineNow {
    pub running: bool,
    pub sheet_break: bool,
    pub gauge_on_sheet: bool,
    /// Multiplier on the nominal speed.
    pub speed_multiplier: f64,
    /// The PLC sends nothing.
    pub silent: bool,
}

impl Default for LineNow {
    fn default() -> Self {
        Self {
            running: true,
            sheet_break: false,
            gauge_on_sheet: true,
            speed_multiplier: 1.0,
            silent: false,
        }
    }
}

pub struct LinePlcNode {
    cfg: LinePlcConfig,
    since_s: f64,
    counter: u8,
    sent: u64,
}

impl LinePlcNode {
    pub fn new(cfg: LinePlcConfig) -> Self {
        Self {
            cfg,
            // The first message goes out at the first step.
            since_s: cfg.period_s,
            counter: 0,
            sent: 0,
        }
    }

    pub fn node_id(&self) -> u8 {
        self.cfg.plc.node_id()
    }

    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// Advances `dt_s` process seconds; a due message goes to `out`.
    pub fn step(&mut self, dt_s: f64, now: &LineNow, out: &mut Vec<CanFrame>) {
        self.since_s += dt_s;
        if self.since_s < self.cfg.period_s {
            return;
        }
        self.since_s = (self.since_s - self.cfg.period_s).min(self.cfg.period_s);
        if now.silent {
            return;
        }
        let speed = if now.running {
            self.cfg.speed_m_min * now.speed_multiplier
        } else {
            0.0
        };
        let status = LineStatus {
            speed_m_min: Some(speed),
            draw: self.cfg.draw,
            running: now.running,
            sheet_break: now.sheet_break,
            gauge_on_sheet: now.gauge_on_sheet && now.running && !now.sheet_break,
            counter: self.counter,
        };
        self.counter = self.counter.wrapping_add(1);
        if let Ok(f) = self.cfg.plc.encode(&status) {
            out.push(f);
            self.sent += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node() -> LinePlcNode {
        let raw = LinePlcConfigRaw {
            enabled: true,
            ..Default::default()
        };
        LinePlcNode::new(raw.validate(1.0).unwrap().unwrap())
    }

    #[test]
    fn sends_at_its_period_with_a_moving_counter_and_the_scenario_state() {
        let mut n = node();
        let plc = LinePlc::new(112).unwrap();
        let mut out = Vec::new();
        for _ in 0..100 {
            n.step(0.01, &LineNow::default(), &mut out);
        }
        assert_eq!(out.len(), 10);
        let s: Vec<LineStatus> = out.iter().map(|f| plc.decode(f).unwrap()).collect();
        assert!(
            s.windows(2)
                .all(|w| w[1].counter == w[0].counter.wrapping_add(1))
        );
        assert!(
            s.iter()
                .all(|s| s.running && s.gauge_on_sheet && !s.sheet_break)
        );
        assert!((s[0].speed_m_min.unwrap() - 150.0).abs() < 0.05);
        out.clear();
        let stopped = LineNow {
            running: false,
            ..LineNow::default()
        };
        n.step(0.1, &stopped, &mut out);
        let s = plc.decode(&out[0]).unwrap();
        assert!(!s.running && !s.gauge_on_sheet && s.speed_m_min == Some(0.0));
        out.clear();
        let silent = LineNow {
            silent: true,
            ..LineNow::default()
        };
        n.step(0.5, &silent, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn config_errors_name_the_key() {
        let bad = [
            (
                "node_id",
                LinePlcConfigRaw {
                    node_id: 0,
                    ..Default::default()
                },
            ),
            (
                "period_s",
                LinePlcConfigRaw {
                    period_s: f64::NAN,
                    ..Default::default()
                },
            ),
            (
                "speed_m_min",
                LinePlcConfigRaw {
                    speed_m_min: -1.0,
                    ..Default::default()
                },
            ),
            (
                "draw",
                LinePlcConfigRaw {
                    draw: f64::INFINITY,
                    ..Default::default()
                },
            ),
        ];
        for (key, mut raw) in bad {
            raw.enabled = true;
            let (k, _) = raw.validate(1.0).unwrap_err();
            assert_eq!(k, format!("line_plc.{key}"));
        }
        assert_eq!(LinePlcConfigRaw::default().validate(1.0).unwrap(), None);
    }
}
