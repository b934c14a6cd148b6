//! The line's state as the CD loop sees it (docs/operations.md): a small state machine over the
//! line PLC's signals and the gauge's traverses. Pure: no clock, no I/O; the caller feeds it
//! once per cycle and once per completed traverse, so a replay gives the same transitions.
//!
//! ```text
//!            any state ── signal missing or stale ──▶ line-signal-lost
//!            any state ── sheet break ──────────────▶ sheet-break
//!            any state ── not running ──────────────▶ stopped
//!            any state ── running, gauge off sheet ─▶ gauge-parked
//!   stopped / sheet-break / gauge-parked / lost ── running, on sheet ──▶ starting
//!   starting ── N consecutive valid traverses at a stable speed ──▶ running
//!   running ── a grade change (a recipe with its line speed) ──▶ starting
//! ```
//!
//! Only `running` closes the loop. A traverse that completes in `starting` counts toward the N
//! only if the state was already `starting` when it began (the first one after entering may hold
//! samples of the break or the stop), is valid, and its speed is within the tolerance of the
//! first counted one; anything else starts the count again. During a grade change a traverse
//! counts only at the grade's speed too, and the count is longer by the grade's transport delay
//! in traverses: the loop closes once film made at the new speed has reached the gauge and the
//! line runs steadily, not while it is still on its way.

/// One of the line's states. Codes are stable: shared memory, the historian and files use them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LineState {
    Stopped,
    Starting,
    Running,
    SheetBreak,
    GaugeParked,
    SignalLost,
}

impl LineState {
    pub const ALL: [LineState; 6] = [
        LineState::Stopped,
        LineState::Starting,
        LineState::Running,
        LineState::SheetBreak,
        LineState::GaugeParked,
        LineState::SignalLost,
    ];

    pub fn code(self) -> u8 {
        match self {
            LineState::Stopped => 1,
            LineState::Starting => 2,
            LineState::Running => 3,
            LineState::SheetBreak => 4,
            LineState::GaugeParked => 5,
            LineState::SignalLost => 6,
        }
    }

    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.code() == code)
    }

    pub fn name(self) -> &'static str {
        match self {
            LineState::Stopped => "stopped",
            LineState::Starting => "starting",
            LineState::Running => "running",
            LineState::SheetBreak => "sheet-break",
            LineState::GaugeParked => "gauge-parked",
            LineState::SignalLost => "line-signal-lost",
        }
    }

    /// The gauge cannot be expected to deliver traverses (line stopped, no sheet, head parked,
    /// or nothing known): the alarm model suppresses what follows from that.
    pub fn gauge_off_sheet(self) -> bool {
        matches!(
            self,
            LineState::Stopped | LineState::SheetBreak | LineState::GaugeParked
        )
    }
}

/// The PLC's signals as the runtime took them (fresh: the caller decides staleness).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LineSignals {
    pub running: bool,
    pub sheet_break: bool,
    pub gauge_on_sheet: bool,
    /// m/min; `None` where the PLC has no speed.
    pub speed_m_min: Option<f64>,
}

/// When the loop may close again after a stop or a break.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EngageRule {
    /// Consecutive valid traverses at a stable speed (≥ 1).
    pub traverses: u32,
    /// Largest speed change over those traverses, % of the first one's speed.
    pub speed_tolerance_pct: f64,
}

impl Default for EngageRule {
    fn default() -> Self {
        Self {
            traverses: 3,
            speed_tolerance_pct: 2.0,
        }
    }
}

/// The state machine. Starts in `starting`: at a runtime start the line may be running, and the
/// loop closes only after the rule's traverses, like after any stop.
#[derive(Debug, Clone, PartialEq)]
pub struct LineStateMachine {
    rule: EngageRule,
    state: LineState,
    /// Traverses counted toward engagement, and the speed of the first.
    counted: u32,
    reference_speed: Option<f64>,
    /// A traverse completing now began before the state was `starting`.
    discard_next: bool,
    transitions: u64,
    /// The speed a grade change goes to, m/min, until the loop closes at it, and the traverses
    /// it counts beyond the rule's.
    grade_speed: Option<f64>,
    grade_extra: u32,
}

impl LineStateMachine {
    pub fn new(rule: EngageRule) -> Self {
        Self {
            rule,
            state: LineState::Starting,
            counted: 0,
            reference_speed: None,
            discard_next: true,
            transitions: 0,
            grade_speed: None,
            grade_extra: 0,
        }
    }

    /// The speed a grade change waits for, m/min; `None` outside one.
    pub fn grade_speed(&self) -> Option<f64> {
        self.grade_speed
    }

    /// A grade change to a line speed of `speed_m_min`: the loop opens (from `running`, to
    /// `starting`) and closes again only by the engage rule with every counted traverse at that
    /// speed, within the rule's tolerance, and `transport_traverses` more (the film at the gauge
    /// when the line reaches the speed was made on the way). Any stop or break on the way keeps
    /// the grade's speed. A running line already at that speed (`now_m_min`, within the rule's
    /// tolerance) changes no grade: the loop stays closed.
    pub fn begin_grade(
        &mut self,
        speed_m_min: f64,
        transport_traverses: u32,
        now_m_min: Option<f64>,
    ) {
        let tolerance = self.rule.speed_tolerance_pct / 100.0 * speed_m_min.abs();
        if self.state == LineState::Running
            && now_m_min.is_some_and(|v| (v - speed_m_min).abs() <= tolerance)
        {
            return;
        }
        self.grade_speed = Some(speed_m_min);
        self.grade_extra = transport_traverses;
        if self.state == LineState::Running {
            self.enter(LineState::Starting);
        } else {
            self.counted = 0;
            self.reference_speed = None;
        }
    }

    pub fn state(&self) -> LineState {
        self.state
    }

    /// Transitions since construction.
    pub fn transitions(&self) -> u64 {
        self.transitions
    }

    /// Traverses counted toward engagement so far (0 outside `starting`).
    pub fn counted(&self) -> u32 {
        self.counted
    }

    fn enter(&mut self, s: LineState) {
        if s != self.state {
            self.state = s;
            self.transitions += 1;
            self.counted = 0;
            self.reference_speed = None;
            self.discard_next = true;
        }
    }

    /// Once per cycle, with the signals if fresh (`None`: missing or stale). Returns the state.
    pub fn on_cycle(&mut self, signals: Option<&LineSignals>) -> LineState {
        let next = match signals {
            None => LineState::SignalLost,
            Some(s) if s.sheet_break => LineState::SheetBreak,
            Some(s) if !s.running => LineState::Stopped,
            Some(s) if !s.gauge_on_sheet => LineState::GaugeParked,
            Some(_) if self.state == LineState::Running => LineState::Running,
            Some(_) => LineState::Starting,
        };
        self.enter(next);
        self.state
    }

    /// Once per completed traverse, after this cycle's [`Self::on_cycle`], with the speed the
    /// signals gave at its completion. Returns the state.
    pub fn on_traverse(&mut self, valid: bool, speed_m_min: Option<f64>) -> LineState {
        if self.state != LineState::Starting {
            return self.state;
        }
        if std::mem::take(&mut self.discard_next) || !valid {
            self.counted = 0;
            self.reference_speed = None;
            return self.state;
        }
        let near =
            |r: f64, v: f64| (v - r).abs() <= self.rule.speed_tolerance_pct / 100.0 * r.abs();
        if let Some(g) = self.grade_speed
            && !speed_m_min.is_some_and(|v| near(g, v))
        {
            // Not at the grade's speed yet (or no speed to tell): nothing counts.
            self.counted = 0;
            self.reference_speed = None;
            return self.state;
        }
        let stable = match (self.reference_speed, speed_m_min) {
            (Some(r), Some(v)) => near(r, v),
            _ => true,
        };
        if !stable {
            // This traverse starts a new count at its own speed.
            self.counted = 0;
        }
        if self.counted == 0 {
            self.reference_speed = speed_m_min;
        }
        self.counted += 1;
        let needed = self.rule.traverses.max(1)
            + if self.grade_speed.is_some() {
                self.grade_extra
            } else {
                0
            };
        if self.counted >= needed {
            self.grade_speed = None;
            self.enter(LineState::Running);
        }
        self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn on(speed: f64) -> LineSignals {
        LineSignals {
            running: true,
            sheet_break: false,
            gauge_on_sheet: true,
            speed_m_min: Some(speed),
        }
    }

    fn engage(m: &mut LineStateMachine, speed: f64) -> u32 {
        let mut traverses = 0;
        while m.state() != LineState::Running {
            m.on_cycle(Some(&on(speed)));
            m.on_traverse(true, Some(speed));
            traverses += 1;
            assert!(traverses < 100);
        }
        traverses
    }

    #[test]
    fn the_loop_closes_after_the_first_discarded_traverse_and_n_valid_ones() {
        let mut m = LineStateMachine::new(EngageRule::default());
        assert_eq!(m.state(), LineState::Starting);
        // The first traverse may have begun before the start: discarded, then three.
        assert_eq!(engage(&mut m, 180.0), 4);
        assert_eq!(m.transitions(), 1);
    }

    #[test]
    fn each_signal_takes_its_state_and_a_running_line_on_sheet_restarts_the_count() {
        let mut m = LineStateMachine::new(EngageRule::default());
        engage(&mut m, 180.0);
        let cases = [
            (None, LineState::SignalLost),
            (
                Some(LineSignals {
                    sheet_break: true,
                    ..on(180.0)
                }),
                LineState::SheetBreak,
            ),
            (
                Some(LineSignals {
                    running: false,
                    ..on(0.0)
                }),
                LineState::Stopped,
            ),
            (
                Some(LineSignals {
                    gauge_on_sheet: false,
                    ..on(180.0)
                }),
                LineState::GaugeParked,
            ),
        ];
        for (signals, state) in cases {
            assert_eq!(m.on_cycle(signals.as_ref()), state);
            // Traverses count for nothing outside `starting`.
            assert_eq!(m.on_traverse(true, Some(180.0)), state);
            assert_eq!(m.on_cycle(Some(&on(180.0))), LineState::Starting);
            assert_eq!(engage(&mut m, 180.0), 4, "after {state:?}");
        }
    }

    #[test]
    fn an_invalid_traverse_or_a_speed_change_starts_the_count_again() {
        let mut m = LineStateMachine::new(EngageRule::default());
        m.on_cycle(Some(&on(180.0)));
        m.on_traverse(true, Some(180.0)); // discarded
        m.on_traverse(true, Some(180.0));
        m.on_traverse(true, Some(180.0));
        m.on_traverse(false, Some(180.0));
        assert_eq!(m.counted(), 0);
        m.on_traverse(true, Some(150.0));
        m.on_traverse(true, Some(150.0));
        // 3 % faster than the first counted: a new count from here.
        m.on_traverse(true, Some(154.5));
        assert_eq!((m.state(), m.counted()), (LineState::Starting, 1));
        m.on_traverse(true, Some(155.0));
        m.on_traverse(true, Some(154.0));
        assert_eq!(m.state(), LineState::Running);
    }

    #[test]
    fn a_grade_change_opens_the_loop_until_the_line_runs_steadily_at_the_grades_speed() {
        let mut m = LineStateMachine::new(EngageRule::default());
        engage(&mut m, 150.0);
        // Already at 150 m/min: loading that grade again changes nothing.
        m.begin_grade(150.0, 2, Some(150.5));
        assert_eq!((m.state(), m.grade_speed()), (LineState::Running, None));
        m.begin_grade(47.4, 2, Some(150.0));
        assert_eq!(
            (m.state(), m.grade_speed()),
            (LineState::Starting, Some(47.4))
        );
        // On the way down nothing counts, however steady a stretch of the ramp is.
        for v in [150.0, 120.0, 100.0, 100.0, 100.0, 100.0, 80.0, 60.0] {
            m.on_cycle(Some(&on(v)));
            assert_eq!(m.on_traverse(true, Some(v)), LineState::Starting, "{v}");
            assert_eq!(m.counted(), 0);
        }
        // There: three valid traverses within the tolerance of 47.4 m/min, and two more for
        // the film made on the way.
        m.on_traverse(true, Some(47.5));
        m.on_traverse(true, Some(47.3));
        assert_eq!(m.counted(), 2);
        m.on_traverse(true, None);
        assert_eq!(m.counted(), 0, "no speed: cannot tell it is there");
        for _ in 0..4 {
            m.on_traverse(true, Some(47.4));
        }
        assert_eq!(m.state(), LineState::Starting);
        m.on_traverse(true, Some(47.4));
        assert_eq!((m.state(), m.grade_speed()), (LineState::Running, None));
        // A stop on the way keeps the grade's speed.
        m.begin_grade(150.0, 0, Some(47.4));
        m.on_cycle(Some(&LineSignals {
            running: false,
            ..on(0.0)
        }));
        assert_eq!(m.grade_speed(), Some(150.0));
        m.on_cycle(Some(&on(47.4)));
        for _ in 0..10 {
            m.on_traverse(true, Some(47.4));
        }
        assert_eq!(m.state(), LineState::Starting);
        // The restart's first traverse was discarded among those ten.
        assert_eq!(engage(&mut m, 150.0), 3);
    }

    #[test]
    fn codes_and_names_are_distinct_and_round_trip() {
        for s in LineState::ALL {
            assert_eq!(LineState::from_code(s.code()), Some(s));
        }
        assert_eq!(LineState::from_code(0), None);
        let mut names: Vec<_> = LineState::ALL.iter().map(|s| s.name()).collect();
        names.dedup();
        assert_eq!(names.len(), 6);
    }
}
