//! Identification benches: a die-response line whose control task is external (a `filmcd ident`
//! command takes its place), and the run of such a command.

use std::process::Command;

use super::{Hil, filmcd_bin, set};

/// The line an identification experiment runs on; the rest is the shipped configs.
pub struct IdentLine {
    pub zones: usize,
    pub lanes: usize,
    /// Plant process seconds per wall second.
    pub scale: f64,
    /// The die's transport delay, s.
    pub delay_s: f64,
    /// The plant's edge neck-in (bends the zone → lane map), lanes.
    pub neck_in_lanes: f64,
}

impl Hil {
    /// A bench for identification: the runtime with its control task external, the profile
    /// and tilt filters off (so the record has the plant's dynamics only), setpoints applied
    /// within a cycle; the plant 100 mm per zone with a 20 s lag and fast heater nodes, so the
    /// die's own dynamics are what the experiment measures.
    pub fn ident_line(tag: &str, line: &IdentLine) -> Hil {
        let mut hil = Hil::new(tag, 10.0, line.scale);
        for t in [&mut hil.rt, &mut hil.plant] {
            set(t, "line.zones", line.zones as i64);
            set(t, "line.lanes", line.lanes as i64);
        }
        set(&mut hil.rt, "tasks.control.process", "external");
        set(&mut hil.rt, "writer.write_period_ms", 10.0);
        set(&mut hil.rt, "writer.max_move_pct", 20.0);
        set(&mut hil.rt, "lanemap.filter_alpha", 0.0);
        set(&mut hil.rt, "lanemap.tilt_alpha", 0.0);
        set(&mut hil.plant, "line.width_mm", 100.0 * line.zones as f64);
        set(&mut hil.plant, "line.time_constant_s", 20.0);
        set(&mut hil.plant, "line.delay_s", line.delay_s);
        set(&mut hil.plant, "line.neck_in_lanes", line.neck_in_lanes);
        set(&mut hil.plant, "can.rate_limit_pct_per_s", 100.0);
        set(&mut hil.plant, "can.output_tau_s", 0.5);
        hil.write();
        hil
    }

    /// Runs `filmcd ident <args>` to its end, its output in `<log>.log` / `<log>.err`; fails the
    /// test with those logs and the runtime's when it does not succeed. Returns its stdout.
    pub fn run_ident(&self, args: &[&str], log: &str) -> String {
        let t0 = std::time::Instant::now();
        let out = Command::new(filmcd_bin())
            .arg("ident")
            .args(args)
            .output()
            .unwrap();
        std::fs::write(self.path(&format!("{log}.log")), &out.stdout).unwrap();
        std::fs::write(self.path(&format!("{log}.err")), &out.stderr).unwrap();
        let (stdout, stderr) = (
            self.read(&format!("{log}.log")),
            self.read(&format!("{log}.err")),
        );
        assert!(
            out.status.success(),
            "filmcd ident {}: {}\n{stderr}\n{stdout}\nruntime: {}",
            args.join(" "),
            out.status,
            self.read("runtime.err")
        );
        eprintln!(
            "filmcd ident {}: {:.1} s wall\n{stderr}{stdout}",
            args.first().copied().unwrap_or_default(),
            t0.elapsed().as_secs_f64()
        );
        stdout
    }
}
