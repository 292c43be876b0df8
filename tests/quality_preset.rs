//! `config/quality/` (the track-quality preset of issue 15) is `config/` with the declared
//! differences and nothing else: a change to the shipped configuration that is not carried into
//! the preset (or a preset change nobody declared) fails here. The differences, as the files'
//! headers list them: the radar's `to_centre` and its situated P_D (by motion, occlusion, range);
//! `[confirmation] rule = "score"` with the shorter coast outside the coverage and the
//! position-uncertainty bound, gnn assignment, coasting time constants and the IMM's sojourn
//! times in the tracker; the tunes `quality` and `quality_1hz`, written by `roadfuse tune` for
//! the same methods as `sim` and `sim_1hz`, with `estimator = "imm"`.

use std::path::{Path, PathBuf};

use roadfuse_fusion::config::{
    AssignmentMethod, ConfirmationRule, EstimatorKind, Method, MethodsFile, SensorsFile,
    TrackerFile,
};
use roadfuse_runtime::config_set::ConfigSet;

fn dir(sub: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(sub)
}

fn read(sub: &str, name: &str) -> String {
    let p = dir(sub).join(name);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn the_runtime_and_ipc_files_are_the_shipped_ones() {
    for name in ["runtime.toml", "iceoryx2.toml"] {
        assert_eq!(read("config/quality", name), read("config", name), "{name}");
    }
}

#[test]
fn the_sensors_differ_only_in_the_radars_reference_point_and_situated_p_d() {
    let base = SensorsFile::from_toml(&read("config", "sensors.toml"), "config").expect("valid");
    let mut q =
        SensorsFile::from_toml(&read("config/quality", "sensors.toml"), "quality").expect("valid");
    let radar = q
        .sensor
        .iter_mut()
        .find(|s| s.group == "radar")
        .expect("a radar");
    assert!(
        radar.to_centre,
        "the preset moves radar detections to the box centre"
    );
    radar.to_centre = false;
    assert!(
        radar.p_detect_by_motion.is_some()
            && radar.occlusion.is_some()
            && radar.p_detect_falloff.is_some(),
        "the radar's P_D by motion, occlusion and range"
    );
    radar.p_detect_by_motion = None;
    radar.occlusion = None;
    radar.p_detect_falloff = None;
    assert_eq!(q, base);
}

#[test]
fn the_tracker_differs_only_in_confirmation_assignment_coasting_and_imm_sojourns() {
    let base = TrackerFile::from_toml(&read("config", "tracker.toml"), "config").expect("valid");
    let mut q =
        TrackerFile::from_toml(&read("config/quality", "tracker.toml"), "quality").expect("valid");
    assert_eq!(q.confirmation.rule, ConfirmationRule::Score);
    assert_eq!(q.association.assignment, AssignmentMethod::Gnn);
    assert!(q.coast.speed_time_constant_s > 0.0 && q.coast.yaw_rate_time_constant_s > 0.0);
    assert_eq!(
        base.confirmation.rule,
        ConfirmationRule::Hits,
        "the paper's"
    );
    assert!(
        q.confirmation.outside_max_coast_s.is_some() && q.confirmation.max_position_sd_m.is_some()
    );
    assert_eq!(
        (
            base.confirmation.outside_max_coast_s,
            base.confirmation.max_position_sd_m
        ),
        (None, None),
        "the paper's: neither"
    );
    q.confirmation.rule = base.confirmation.rule;
    q.confirmation.outside_max_coast_s = None;
    q.confirmation.max_position_sd_m = None;
    q.association.assignment = base.association.assignment;
    q.coast = base.coast;
    q.imm.sojourn_s = base.imm.sojourn_s;
    assert_eq!(q, base);
}

#[test]
fn the_methods_add_tuned_imm_tunes_for_the_sim_tunes_methods_and_nothing_else() {
    let base = MethodsFile::from_toml(&read("config", "methods.toml"), "config").expect("valid");
    let mut q =
        MethodsFile::from_toml(&read("config/quality", "methods.toml"), "quality").expect("valid");
    for (tune, from) in [("quality", "sim"), ("quality_1hz", "sim_1hz")] {
        let added = q.tune.remove(tune).unwrap_or_else(|| panic!("tune {tune}"));
        let want = &base.tune[from];
        assert_eq!(
            added.keys().collect::<Vec<_>>(),
            want.keys().collect::<Vec<_>>(),
            "{tune}: the methods of {from}"
        );
        for (m, p) in added {
            assert_eq!(p.estimator, EstimatorKind::Imm, "{tune}.{m}");
            assert!(
                p.source
                    .as_deref()
                    .is_some_and(|s| s.contains("roadfuse tune")),
                "{tune}.{m}: says where it comes from: {:?}",
                p.source
            );
            assert_eq!(
                p.motion, want[&m].motion,
                "{tune}.{m}: the motion model of {from}"
            );
        }
    }
    assert_eq!(q, base);
}

#[test]
fn the_preset_loads_and_every_method_resolves_as_an_imm_with_the_score_rule() {
    let set = ConfigSet::load(Some(&dir("config/quality"))).expect("the preset loads");
    for tune in ["quality", "quality_1hz"] {
        for m in Method::ALL {
            if tune == "quality_1hz" && m == Method::Radar {
                continue; // as sim_1hz: no radar-only 1 Hz tune
            }
            let cfg = set
                .resolve(m, tune)
                .unwrap_or_else(|e| panic!("{tune}/{m}: {e}"));
            assert_eq!(cfg.estimator, EstimatorKind::Imm, "{tune}/{m}");
            assert_eq!(cfg.confirmation.rule, ConfirmationRule::Score, "{tune}/{m}");
        }
    }
}
