//! The three processes for the ground's fault smoke tests (`ground_*.rs`): sim-link serve, onboard,
//! and as many grounds as a test starts, each on the same radio and pose port.
#![allow(dead_code)]

use std::path::PathBuf;
use std::time::Duration;

use e2e_tests::{
    Csv, Proc, binaries, onboard_sim_args, out_dir, wait_file, wait_json, workspace_root,
};

pub fn s(v: &str) -> String {
    v.to_owned()
}

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// Waits up to `limit` for `p` to exit 0.
pub fn exit_0(p: &mut Proc, limit: Duration) {
    match p.wait_for(limit) {
        Some(st) if st.success() => {}
        other => panic!("{} ended with {other:?}:\n{}", p.name(), p.log_text()),
    }
}

fn spawn_onboard(args: &[String], out: &std::path::Path, name: &str) -> Proc {
    let onboard = Proc::spawn(&binaries().join("onboard"), args, out, name);
    onboard.wait_line("rt-loop: SCHED_FIFO", Duration::from_secs(20));
    onboard
}

/// sim-link and onboard running, ready for a ground.
pub struct Flight {
    pub serve: Proc,
    pub onboard: Proc,
    pub out: PathBuf,
    /// The telemetry CSV every ground of the test is pointed at.
    pub csv: PathBuf,
    ground_tty: String,
    pose: String,
    scenario: String,
    onboard_args: Vec<String>,
}

impl Flight {
    /// Starts sim-link (the e2e smoke scenario, `lab`) and onboard, each once the one before is ready.
    pub fn start(name: &str, exit_when_done: bool) -> Self {
        Self::start_with(name, exit_when_done, |c| c)
    }

    /// As [`Self::start`], with the onboard config sim-link wrote passed through `edit` first.
    pub fn start_with(name: &str, exit_when_done: bool, edit: impl Fn(String) -> String) -> Self {
        Self::start_serving(name, exit_when_done, &[], edit)
    }

    /// As [`Self::start_with`], with `serve_args` appended to sim-link's command line.
    pub fn start_serving(
        name: &str,
        exit_when_done: bool,
        serve_args: &[&str],
        edit: impl Fn(String) -> String,
    ) -> Self {
        let bins = binaries();
        let out = out_dir(name);
        let scenario = workspace_root()
            .join("tests/scenarios/e2e-smoke.toml")
            .display()
            .to_string();
        let pose = format!("127.0.0.1:{}", free_port());
        let mut args = vec![
            s("serve"),
            s("--scenario"),
            scenario.clone(),
            s("--profile"),
            s("lab"),
            s("--ground-pose"),
            pose.clone(),
            s("--motor-bind"),
            s("127.0.0.1:0"),
            s("--info-json"),
            out.join("info.json").display().to_string(),
            s("--out"),
            out.join("report").display().to_string(),
        ];
        if exit_when_done {
            args.push(s("--exit-when-done"));
        }
        args.extend(serve_args.iter().map(|a| s(a)));
        let mut serve = Proc::spawn(&bins.join("sim-link"), &args, &out, "sim-link");
        let info = wait_json(&out.join("info.json"), &mut serve, Duration::from_secs(20));
        let field = |k: &str| info[k].as_str().expect("info.json field").to_owned();
        let mut onboard_args = onboard_sim_args(&info);
        assert_eq!(onboard_args[0], "--config");
        let config = std::path::Path::new(&onboard_args[1]);
        let text = std::fs::read_to_string(config).expect("the onboard config");
        let edited = out.join("onboard.toml");
        std::fs::write(&edited, edit(text)).expect("write the onboard config");
        onboard_args[1] = edited.display().to_string();
        onboard_args.push(s("--insecure"));
        let onboard = spawn_onboard(&onboard_args, &out, "onboard");
        Self {
            serve,
            onboard,
            csv: out.join("telemetry.csv"),
            out,
            ground_tty: field("ground_tty"),
            pose,
            scenario,
            onboard_args,
        }
    }

    /// Starts another onboard daemon (log `name`.log) on the vehicle's port, as the first one was
    /// started, and waits until its loop runs.
    pub fn start_onboard(&self, name: &str) -> Proc {
        spawn_onboard(&self.onboard_args, &self.out, name)
    }

    /// Starts a ground (log `name`.log) writing its summary to `summary` in the output directory.
    pub fn ground(&self, name: &str, summary: &str) -> Proc {
        self.ground_with_csv(name, summary, &self.csv)
    }

    /// As [`Self::ground`], with the telemetry CSV at `csv`.
    pub fn ground_with_csv(&self, name: &str, summary: &str, csv: &std::path::Path) -> Proc {
        Proc::spawn(
            &binaries().join("ground"),
            &self.ground_args(summary, csv),
            &self.out,
            name,
        )
    }

    /// As [`Self::ground`], with the ground's config file holding `config` (TOML).
    pub fn ground_with_config(&self, name: &str, summary: &str, config: &str) -> Proc {
        let path = self.out.join(format!("{name}.toml"));
        std::fs::write(&path, config).expect("write the ground config");
        let mut args = self.ground_args(summary, &self.csv);
        args.extend([s("--config"), path.display().to_string()]);
        Proc::spawn(&binaries().join("ground"), &args, &self.out, name)
    }

    fn ground_args(&self, summary: &str, csv: &std::path::Path) -> Vec<String> {
        vec![
            s("--serial"),
            self.ground_tty.clone(),
            s("--baud"),
            s("57600"),
            s("--pose"),
            s("sim"),
            s("--pose-bind"),
            self.pose.clone(),
            s("--scenario"),
            self.scenario.clone(),
            s("--telemetry-csv"),
            csv.display().to_string(),
            s("--summary-json"),
            self.out.join(summary).display().to_string(),
            s("--insecure"),
        ]
    }

    /// Waits until the CSV shows the vehicle armed, nominal, at mission time ≥ `t` [s].
    pub fn wait_flying(&self, ground: &mut Proc, t: f64) {
        wait_file(&self.csv, ground, Duration::from_secs(40), |text| {
            let c = Csv::parse(text)?;
            let (mt, arm, fs) = (c.col("mission_t_s"), c.col("arm"), c.col("failsafe"));
            c.rows().iter().find_map(|row| {
                let at: f64 = row[mt].parse().ok()?;
                (at >= t && row[arm] == "Armed" && row[fs] == "Nominal").then_some(at)
            })
        });
    }
}
