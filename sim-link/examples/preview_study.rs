//! EXPERIMENT, not product: what an onboard trajectory preview would buy during loss bursts
//! (docs/simulator.md, "What an onboard trajectory preview would buy (experiment)").
//!
//! `cargo run --release -p sim-link --features preview-study --example preview_study`
//!
//! The vehicle is given an oracle of the scenario's reference (the lockstep knows it; a real
//! vehicle would need it uploaded). Once the last frame is older than `after`, it flies the last
//! frame moved by the reference's change since then, in acceleration: the frame's θd, φd, ũ are
//! inverted through the ground law's map (ground/src/law.rs: v4 = R(ψ) w / (ũ − g),
//! θd = atan v4x, φd = atan(v4y / √(1 + v4x²))) to the world acceleration it commanded, a_cmd;
//! a(t) = a_cmd + a_ref(t) − a_ref(t_last) is mapped back to θd, φd, ũ, the rates from the
//! reference's jerk (the map's chain rule, ψ̇ taken as 0), θ̈d, φ̈d from differencing those rates
//! over ±5 ms. The ground's correction and β are so held constant over the gap; only the
//! feed-forward moves. τ̃ψ stays the hold's (the yaw trim).
//!
//! Time alignment is the lockstep's mission clock (the ground's; the frame is taken to be the
//! setpoint for its arrival, which is what the ground's delay compensation aims at). A real
//! feature would align by the frame sequence.
//!
//! The lockstep loop is a copy of `sim_link::lockstep::fly` (the mission clock has to reach the
//! oracle each tick) without the event and timeline recording; the study first checks that it
//! flies bit-identical metrics to `fly_paper` without the oracle.
//!
//! Prints one markdown table per case group: crashed, median MAE ξ, median / worst AME ξ [mm],
//! rotor-at-0 % time summed (`saturated_low_s`), Hold and LevelDescend time summed [s].

use std::sync::{Arc, Mutex};
use std::time::Duration;

use ground::gains::GroundGains;
use ground::scenario::Scenario;
use ground::station::{MissionPhase, Station};
use ground::trajectory::Reference;
use onboard::law::AttitudeSetpoint;
use onboard::setpoint_hold::{HeldSetpoint, SetpointValues};
use onboard::vehicle_node::{SetpointPreview, VehicleNode};
use protocol::{ArmState, MAX_FRAME_LEN};
use rayon::prelude::*;
use sim_link::faults::Direction;
use sim_link::link_model::LinkModel;
use sim_link::lockstep::{FlightConfig, fly_paper, onboard_imu};
use sim_link::metrics::{LinkCounts, Metrics};
use sim_link::plant::VehicleAirframe;
use sim_link::sim_vehicle::{MissionView, Observed, SimVehicle, SimVehicleConfig};
use sim_link::taps::Tap;

/// Half-width of the difference that gives θ̈d, φ̈d from the oracle's rates \[s\].
const ACC_DIFF_S: f64 = 0.005;
/// Bound of that θ̈d, φ̈d \[rad/s²\], as the hold's own estimate (onboard DEFAULT_ANGLE_ACC_LIMIT).
const ACC_LIMIT: f64 = 20.0;

/// The reference oracle (see the module doc).
#[derive(Debug)]
struct Oracle {
    reference: Reference,
    /// Mission time of the current tick \[s\], written by the loop before the node's tick.
    clock: Arc<Mutex<Option<f64>>>,
    /// Frame age past which the oracle flies.
    after: Duration,
    gravity: f64,
    u_min: f64,
    u_max: f64,
    tilt_limit: f64,
    /// Longest frame age the oracle flew \[s\] (reported per flight).
    longest_s: f64,
}

/// θd, φd, θ̇d, φ̇d of the ground law's map for world acceleration `w` [m/s²] with rate `dw`
/// [m/s³], vertical ũ with rate `du`, at yaw `psi` (ψ̇ = 0).
fn attitude_of(w: [f64; 2], dw: [f64; 2], u: f64, du: f64, psi: f64, g: f64) -> [f64; 4] {
    let (s, c) = psi.sin_cos();
    let k = 1.0 / (u - g);
    let rw = [c * w[0] + s * w[1], s * w[0] - c * w[1]];
    let rdw = [c * dw[0] + s * dw[1], s * dw[0] - c * dw[1]];
    let (a, b) = (rw[0] * k, rw[1] * k);
    let da = rdw[0] * k - rw[0] * du * k * k;
    let db = rdw[1] * k - rw[1] * du * k * k;
    let one_a2 = 1.0 + a * a;
    let sq = one_a2.sqrt();
    let q = b / sq;
    let dq = db / sq - b * a * da / (one_a2 * sq);
    [a.atan(), q.atan(), da / one_a2, dq / (1.0 + q * q)]
}

impl Oracle {
    /// The world acceleration [ẍ, ÿ] and ũ the frame `sp` commanded at yaw `psi`.
    fn commanded(&self, sp: &SetpointValues, psi: f64) -> ([f64; 2], f64) {
        let v4x = sp.theta_d.tan();
        let v4y = sp.phi_d.tan() * (1.0 + v4x * v4x).sqrt();
        let m = sp.u_tilde - self.gravity;
        let (s, c) = psi.sin_cos();
        // R(ψ) is its own inverse.
        let (gx, gy) = (m * v4x, m * v4y);
        ([c * gx + s * gy, s * gx - c * gy], sp.u_tilde)
    }

    /// θd, φd, θ̇d, φ̇d and ũ at mission time `t` for the commanded acceleration `(w0, u0)` of a
    /// frame sent for `t_last`.
    fn at(&self, w0: [f64; 2], u0: f64, t_last: f64, t: f64, psi: f64) -> ([f64; 4], f64) {
        let r0 = self.reference.sample(t_last);
        let r = self.reference.sample(t);
        let w = [w0[0] + r.x[2] - r0.x[2], w0[1] + r.y[2] - r0.y[2]];
        let u_raw = u0 + r.z[2] - r0.z[2];
        let u = u_raw.clamp(self.u_min, self.u_max);
        let du = if u == u_raw { r.z[3] } else { 0.0 };
        let att = attitude_of(w, [r.x[3], r.y[3]], u, du, psi, self.gravity);
        (att, u)
    }
}

impl SetpointPreview for Oracle {
    fn adjust(
        &mut self,
        held: &HeldSetpoint,
        last: Option<(SetpointValues, Duration)>,
        psi: f64,
        _now: Duration,
    ) -> Option<HeldSetpoint> {
        if held.age <= self.after {
            return None;
        }
        let (sp, _) = last?;
        let t = (*self.clock.lock().ok()?)?;
        let t_last = t - held.age.as_secs_f64();
        if t_last < 0.0 {
            return None;
        }
        self.longest_s = self.longest_s.max(held.age.as_secs_f64());
        let (w0, u0) = self.commanded(&sp, psi);
        let (att, u) = self.at(w0, u0, t_last, t, psi);
        let (ahead, _) = self.at(w0, u0, t_last, t + ACC_DIFF_S, psi);
        let (behind, _) = self.at(w0, u0, t_last, t - ACC_DIFF_S, psi);
        let acc =
            |i: usize| ((ahead[i] - behind[i]) / (2.0 * ACC_DIFF_S)).clamp(-ACC_LIMIT, ACC_LIMIT);
        let lim = self.tilt_limit;
        let axis = |angle: f64, rate: f64, acc: f64| {
            if angle.abs() >= lim || !angle.is_finite() {
                (angle.clamp(-lim, lim), 0.0, 0.0)
            } else {
                (angle, rate, acc)
            }
        };
        let (theta_d, theta_rate_d, theta_acc_d) = axis(att[0], att[2], acc(2));
        let (phi_d, phi_rate_d, phi_acc_d) = axis(att[1], att[3], acc(3));
        Some(HeldSetpoint {
            attitude: AttitudeSetpoint {
                theta_d,
                phi_d,
                theta_rate_d,
                phi_rate_d,
                theta_acc_d,
                phi_acc_d,
            },
            u_tilde: u,
            ..*held
        })
    }
}

/// One way of flying the gaps.
#[derive(Debug, Clone, Copy)]
struct Variant {
    name: &'static str,
    /// `None`: the product (the hold and the failsafe as they are, flown by `fly_paper`).
    oracle_after_ms: Option<u64>,
    /// `failsafe.stale_after_s`, `failsafe.level_after_s` \[s\] (`None`: the defaults).
    failsafe: Option<(f64, f64)>,
}

const VARIANTS: &[Variant] = &[
    Variant {
        name: "hold (product)",
        oracle_after_ms: None,
        failsafe: None,
    },
    Variant {
        name: "oracle past 60 ms, Hold 0.2 s, LevelDescend 0.5 s",
        oracle_after_ms: Some(60),
        failsafe: None,
    },
    Variant {
        name: "oracle past 60 ms, Hold 1.0 s, LevelDescend 1.5 s",
        oracle_after_ms: Some(60),
        failsafe: Some((1.0, 1.5)),
    },
    Variant {
        name: "oracle past 100 ms, Hold 1.0 s, LevelDescend 1.5 s",
        oracle_after_ms: Some(100),
        failsafe: Some((1.0, 1.5)),
    },
    Variant {
        name: "oracle past 60 ms, Hold 2.0 s, LevelDescend 3.0 s",
        oracle_after_ms: Some(60),
        failsafe: Some((2.0, 3.0)),
    },
];

struct Case {
    name: &'static str,
    scenarios: &'static [&'static str],
    profile: &'static str,
    sets: &'static [&'static str],
    seeds: std::ops::RangeInclusive<u64>,
}

const CASES: &[Case] = &[
    Case {
        name: "lab, 10 % loss in bursts of 4",
        scenarios: &["paper-15"],
        profile: "lab",
        sets: &["link.loss.mean=0.1", "link.loss.burst_len=4"],
        seeds: 1..=5,
    },
    Case {
        name: "lab, 10 % loss in bursts of 8",
        scenarios: &["paper-15"],
        profile: "lab",
        sets: &["link.loss.mean=0.1", "link.loss.burst_len=8"],
        seeds: 1..=5,
    },
    Case {
        name: "lab, 10 % loss in bursts of 16",
        scenarios: &["paper-15"],
        profile: "lab",
        sets: &["link.loss.mean=0.1", "link.loss.burst_len=16"],
        seeds: 1..=5,
    },
    Case {
        name: "harsh paper-15",
        scenarios: &["paper-15"],
        profile: "harsh",
        sets: &[],
        seeds: 1..=20,
    },
    Case {
        name: "harsh paper-18",
        scenarios: &["paper-18"],
        profile: "harsh",
        sets: &[],
        seeds: 1..=20,
    },
    Case {
        name: "ideal",
        scenarios: &["paper-15", "paper-18"],
        profile: "ideal",
        sets: &[],
        seeds: 1..=1,
    },
    Case {
        name: "lab",
        scenarios: &["paper-15", "paper-18"],
        profile: "lab",
        sets: &[],
        seeds: 1..=5,
    },
];

fn config(scenario: &str, profile: &str, sets: &[&str], seed: u64) -> FlightConfig {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let profile = sim_link::knobs::resolve(profile, &sets).expect("profile");
    let scenario = Scenario::builtin(scenario).expect("scenario");
    FlightConfig::paper(scenario, profile, seed, false)
}

/// `sim_link::lockstep::fly` without events and timeline, writing the mission clock to `clock`
/// before each vehicle tick.
fn fly_clocked(
    cfg: &FlightConfig,
    node: &mut VehicleNode,
    station: &mut Station,
    clock: &Mutex<Option<f64>>,
) -> Metrics {
    let airframe = VehicleAirframe::new(&cfg.plant_vehicle());
    let scenario = &cfg.scenario;
    let profile = &cfg.profile;
    let hz = sim_link::lockstep::CONTROL_HZ;
    let max_ticks = ((scenario.duration_s + sim_link::lockstep::MISSION_MARGIN_S) * f64::from(hz))
        .round() as u64;
    let mut vehicle = SimVehicle::new(SimVehicleConfig {
        scenario,
        profile,
        seed: cfg.seed,
        body: cfg.plant_body(),
        airframe: &airframe,
        faults: &cfg.faults,
        record: false,
    });
    let outages = &cfg.faults.link_outages;
    let mut uplink = LinkModel::new(profile.link, Direction::Uplink, outages, cfg.seed);
    let mut downlink = LinkModel::new(profile.link, Direction::Downlink, outages, cfg.seed);
    let (mut up_tap, mut down_tap) = (Tap::new(), Tap::new());
    let mut tx = [0u8; MAX_FRAME_LEN];
    let mut started = false;
    let mut down_ticks: u64 = 0;
    for k in 0..=max_ticks {
        let now = Duration::from_millis(k);
        let mission_t = station.mission_time(now);
        let sensed = vehicle.sense(now, mission_t);
        if let Some(p) = sensed.pose {
            let meas = ground::pose_filter::PoseMeasurement {
                pos: p.pos,
                psi: p.psi,
                captured_at: p.captured_at,
            };
            station.handle_pose(meas, now);
        }
        while let Some(n) = station.poll_transmit(now, &mut tx) {
            uplink.push(now, &tx[..n]);
        }
        uplink.poll(now, |bytes| {
            up_tap.feed(bytes);
            node.handle_bytes(bytes, now);
        });
        *clock.lock().expect("clock") = station.mission_time(now);
        let imu = sensed.imu.map(|r| onboard_imu(now, &r));
        let act = node.tick(imu.as_ref(), now);
        while let Some(n) = node.poll_transmit(now, &mut tx) {
            downlink.push(now, &tx[..n]);
        }
        downlink.poll(now, |bytes| {
            down_tap.feed(bytes);
            station.handle_bytes(bytes, now);
        });
        while station.poll_event().is_some() {}
        while node.poll_event().is_some() {}
        if !started && station.mission_time(now).is_some() {
            started = true;
            uplink.set_mission_start(now);
            downlink.set_mission_start(now);
        }
        let status = station.status(now);
        let observed = Observed {
            setpoint: up_tap.setpoint(),
            beta12: status.beta12,
            beta3: down_tap.beta3(),
            failsafe: node.failsafe_state(),
            off_reference: station.phase() == MissionPhase::Landing,
        };
        let aborted = station.phase() == MissionPhase::Aborted;
        down_ticks = if matches!(node.arm_state(), ArmState::Armed | ArmState::Landing) {
            0
        } else {
            down_ticks + 1
        };
        let mission = MissionView {
            t: station.mission_time(now),
            finished: station.phase().flight_over() && !aborted,
        };
        vehicle.step(&act.duty, mission, &observed);
        let over = station.phase().is_finished() && (!aborted || down_ticks >= 500);
        if vehicle.crashed() || over || k == max_ticks {
            break;
        }
    }
    let counts = LinkCounts::of(&uplink, node.link_stats());
    vehicle.finish(profile.name, cfg.seed, 0.0, counts).0
}

/// The flight's metrics and, with the oracle, the longest gap it flew \[s\].
fn flight(cfg: &FlightConfig, v: Variant) -> (Metrics, Option<f64>) {
    let Some(after_ms) = v.oracle_after_ms else {
        return (fly_paper(cfg).metrics, None);
    };
    let mut nc = cfg.node_config();
    if let Some((stale, level)) = v.failsafe {
        nc.failsafe.stale_after_s = stale;
        nc.failsafe.level_after_s = level;
    }
    let clock = Arc::new(Mutex::new(None));
    let gains = GroundGains::paper();
    let oracle = Oracle {
        reference: cfg.scenario.reference.clone(),
        clock: clock.clone(),
        after: Duration::from_millis(after_ms),
        gravity: gains.gravity_mps2,
        u_min: gains.u_tilde_min,
        u_max: gains.u_tilde_max,
        tilt_limit: gains.tilt_limit_rad,
        longest_s: 0.0,
    };
    let oracle = Arc::new(Mutex::new(oracle));
    let mut node = VehicleNode::new(&nc).with_preview(oracle.clone());
    let mut station = cfg.station();
    let m = fly_clocked(cfg, &mut node, &mut station, &clock);
    let longest = oracle.lock().expect("oracle").longest_s;
    (m, Some(longest))
}

/// The copied loop must fly what the library's does when nothing is hooked in.
fn check_loop_copy() {
    for (scenario, profile, sets) in [
        (
            "paper-15",
            "lab",
            &["link.loss.mean=0.1", "link.loss.burst_len=8"][..],
        ),
        ("paper-18", "harsh", &[][..]),
    ] {
        let cfg = config(scenario, profile, sets, 2);
        let mut reference = fly_paper(&cfg).metrics;
        reference.wall_s = 0.0;
        let mut node = VehicleNode::new(&cfg.node_config());
        let mut station = cfg.station();
        let copy = fly_clocked(&cfg, &mut node, &mut station, &Mutex::new(None));
        assert_eq!(
            copy, reference,
            "{scenario} {profile}: the loop copy differs"
        );
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn main() {
    let per_flight = match std::env::args().nth(1).as_deref() {
        None => false,
        Some("--per-flight") => true,
        Some(_) => {
            eprintln!("usage: preview_study [--per-flight]");
            std::process::exit(2);
        }
    };
    check_loop_copy();
    println!(
        "| case | variant | crashed | MAE ξ median [mm] | AME ξ median / worst [mm] | rotor at 0 % [s] | Hold / LevelDescend [s] | flights ≠ product |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    for case in CASES {
        let flights: Vec<FlightConfig> = case
            .scenarios
            .iter()
            .flat_map(|s| case.seeds.clone().map(move |seed| (*s, seed)))
            .map(|(s, seed)| config(s, case.profile, case.sets, seed))
            .collect();
        let mut product: Option<Vec<Metrics>> = None;
        for v in VARIANTS {
            let (m, longest): (Vec<Metrics>, Vec<Option<f64>>) = flights
                .par_iter()
                .map(|cfg| {
                    let (mut m, longest) = flight(cfg, *v);
                    m.wall_s = 0.0;
                    (m, longest)
                })
                .unzip();
            let crashed = m.iter().filter(|m| m.crashed).count();
            let mae = median(m.iter().map(|m| m.mae_xi_m * 1e3).collect());
            let ame: Vec<f64> = m.iter().map(|m| m.ame_xi_m * 1e3).collect();
            let worst = ame.iter().cloned().fold(0.0, f64::max);
            let sat: f64 = m.iter().map(|m| m.saturated_low_s).sum();
            let hold: f64 = m.iter().map(|m| m.failsafe_hold_s).sum();
            let level: f64 = m.iter().map(|m| m.failsafe_level_s).sum();
            let base = product.get_or_insert_with(|| m.clone());
            let differ = m.iter().zip(base.iter()).filter(|(a, b)| a != b).count();
            println!(
                "| {} | {} | {}/{} | {:.2} | {:.0} / {:.0} | {:.3} | {:.2} / {:.2} | {} |",
                case.name,
                v.name,
                crashed,
                m.len(),
                mae,
                median(ame),
                worst,
                sat,
                hold,
                level,
                differ
            );
            if per_flight {
                for (m, longest) in m.iter().zip(&longest) {
                    let longest =
                        longest.map_or(String::new(), |s| format!("longest gap {s:.2} s"));
                    println!(
                        "|  | {} seed {} | {} | {:.2} | {:.0} | {:.3} | {:.2} / {:.2} | {} {} |",
                        m.scenario,
                        m.seed,
                        m.crashed,
                        m.mae_xi_m * 1e3,
                        m.ame_xi_m * 1e3,
                        m.saturated_low_s,
                        m.failsafe_hold_s,
                        m.failsafe_level_s,
                        m.crash
                            .map_or(String::new(), |c| format!("{} at {:.2} s", c.reason, c.t)),
                        longest,
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn oracle() -> Oracle {
        let g = GroundGains::paper();
        Oracle {
            reference: Reference::paper15(),
            clock: Arc::new(Mutex::new(None)),
            after: Duration::from_millis(60),
            gravity: g.gravity_mps2,
            u_min: g.u_tilde_min,
            u_max: g.u_tilde_max,
            tilt_limit: g.tilt_limit_rad,
            longest_s: 0.0,
        }
    }

    #[test]
    fn a_frame_inverted_and_mapped_back_is_the_frame() {
        let o = oracle();
        let sp = SetpointValues {
            theta_d: 0.21,
            phi_d: -0.47,
            u_tilde: -0.8,
            ..Default::default()
        };
        for psi in [0.0, 0.4, -2.9] {
            let (w, u) = o.commanded(&sp, psi);
            // No time passed: the reference adds nothing.
            let (att, u2) = o.at(w, u, 30.0, 30.0, psi);
            assert!((att[0] - 0.21).abs() < 1e-12 && (att[1] + 0.47).abs() < 1e-12);
            assert_eq!(u2, u);
        }
    }

    #[test]
    fn the_rates_are_the_derivative_of_the_angles() {
        let o = oracle();
        let sp = SetpointValues {
            theta_d: 0.1,
            phi_d: 0.3,
            u_tilde: 0.2,
            ..Default::default()
        };
        let (w, u) = o.commanded(&sp, 0.1);
        let h = 1e-5;
        for t in [31.0, 40.3, 55.7] {
            let (att, _) = o.at(w, u, 30.0, t, 0.1);
            let (up, _) = o.at(w, u, 30.0, t + h, 0.1);
            let (down, _) = o.at(w, u, 30.0, t - h, 0.1);
            for i in 0..2 {
                let fd = (up[i] - down[i]) / (2.0 * h);
                assert!(
                    (att[2 + i] - fd).abs() < 1e-6,
                    "t {t} axis {i}: {} vs {fd}",
                    att[2 + i]
                );
            }
        }
    }
}
