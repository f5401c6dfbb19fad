//! `eval --proxy N` through the real binary (real pedestrian cut-outs placed in the real dev
//! frames): the cases are seeded and deterministic, every case is counted once per grouping,
//! and a pedestrian placed alone on open ground is found (the control that says the
//! composition itself does not destroy the body).
//!
//! Reads the shared data (`../shared/data/lidar`); prints SKIPPED and passes when it is absent.

use std::process::Command;

fn data_present() -> bool {
    ugv_perception::tools::dataset::shared_lidar_dir()
        .is_some_and(|d| d.join("lidarnet_objects/lidarnet_objects.csv").is_file())
}

fn proxy(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .arg("eval")
        .args(args)
        .output()
        .expect("binary runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Rows of one variant: (group, bin, cases, pedestrians found).
fn rows(text: &str, variant: &str) -> Vec<(String, String, usize, usize)> {
    text.lines()
        .filter(|l| l.starts_with(&format!("| {variant} |")))
        .map(|l| {
            let f: Vec<&str> = l.split('|').map(str::trim).collect();
            let found: usize = f[5].split('/').next().unwrap().parse().unwrap();
            (
                f[2].to_string(),
                f[3].to_string(),
                f[4].parse().unwrap(),
                found,
            )
        })
        .collect()
}

#[test]
fn proxy_cases_are_seeded_counted_and_the_alone_control_is_found() {
    if !data_present() {
        println!("SKIPPED: no shared data");
        return;
    }
    let a = proxy(&["--proxy", "96", "--proxy-seed", "7"]);
    assert_eq!(
        a,
        proxy(&["--proxy", "96", "--proxy-seed", "7"]),
        "deterministic"
    );
    assert!(a.starts_with("proxy: 96 cases (seed 7)"), "{a}");
    let b = proxy(&["--proxy", "96", "--proxy-seed", "8"]);
    assert_ne!(a, b, "another seed draws other cases");
    for variant in ["adaptive", "traditional"] {
        let r = rows(&a, variant);
        let all = r.iter().find(|x| x.0 == "all").expect("pooled row");
        assert_eq!(all.2, 96);
        for group in ["data", "gap", "kind", "source"] {
            let n: usize = r.iter().filter(|x| x.0 == group).map(|x| x.2).sum();
            assert_eq!(n, 96, "{group} bins hold every case once");
            let found: usize = r.iter().filter(|x| x.0 == group).map(|x| x.3).sum();
            assert_eq!(found, all.3, "{group}");
        }
        let alone = r
            .iter()
            .find(|x| x.0 == "kind" && x.1 == "alone")
            .expect("alone cases drawn");
        assert!(alone.2 >= 5, "{alone:?}");
        assert!(
            alone.3 * 10 >= alone.2 * 9,
            "{variant}: a pedestrian alone on open ground is found: {alone:?}"
        );
    }
}

#[test]
fn proxy_refuses_zero_cases() {
    if !data_present() {
        println!("SKIPPED: no shared data");
        return;
    }
    let out = Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .args(["eval", "--proxy", "0"])
        .output()
        .expect("binary runs");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--proxy"));
}

/// The far proxy's arguments for `cases` cases: all around, 15–30 m, the three sensors mixed.
fn far_args(cases: &str) -> [&str; 8] {
    [
        "--roi",
        "-20,20,-20,20",
        "--proxy",
        cases,
        "--proxy-range",
        "15,30",
        "--proxy-sensor",
        "mix",
    ]
}

#[test]
fn the_far_proxy_places_cases_in_its_range_on_the_target_sensors() {
    if !data_present() {
        println!("SKIPPED: no shared data");
        return;
    }
    let args = far_args("48");
    let a = proxy(&args);
    assert_eq!(a, proxy(&args), "deterministic");
    assert!(a.starts_with("proxy: 48 cases"), "{a}");
    let r = rows(&a, "adaptive");
    let all = r.iter().find(|x| x.0 == "all").expect("pooled row");
    assert_eq!(all.2, 48);
    // Every case lies in a 5 m bin of 15–30 m and is re-sampled as one of the three sensors.
    let bins: Vec<&str> = r
        .iter()
        .filter(|x| x.0 == "range")
        .map(|x| x.1.as_str())
        .collect();
    assert!(
        bins.iter()
            .all(|b| ["15-20 m", "20-25 m", "25-30 m"].contains(b)),
        "{bins:?}"
    );
    for group in ["range", "sensor", "mount", "range, kind"] {
        let n: usize = r.iter().filter(|x| x.0 == group).map(|x| x.2).sum();
        assert_eq!(n, 48, "{group} bins hold every case once");
    }
    assert!(r.iter().filter(|x| x.0 == "sensor").count() >= 2, "{r:?}");
    // The standard proxy is not changed by the new options' existence: no far groups.
    let std = proxy(&["--proxy", "48"]);
    assert!(!std.contains("| sensor |") && !std.contains("| range, kind |"));
    // The sensor re-samples the hosts itself.
    let out = Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .args([
            "eval",
            "--proxy",
            "8",
            "--proxy-sensor",
            "32",
            "--keep-rings",
            "2",
        ])
        .output()
        .expect("binary runs");
    assert!(!out.status.success());
}

/// Pedestrians found and obstacles per found pedestrian of the pooled adaptive row.
fn pooled(text: &str) -> (usize, f64) {
    let l = text
        .lines()
        .find(|l| l.starts_with("| adaptive | all | all |"))
        .expect("pooled row");
    let f: Vec<&str> = l.split('|').map(str::trim).collect();
    (
        f[5].split('/').next().unwrap().parse().unwrap(),
        f[10].parse().unwrap(),
    )
}

#[test]
fn far_pedestrians_beside_poles_are_cut_from_short_components() {
    if !data_present() {
        println!("SKIPPED: no shared data");
        return;
    }
    // Real cut-outs 15–30 m away beside the dev frames' real structures and cars, as 32-,
    // 40- and 64-beam sensors see them: the person pass searching components of 0.8–1.2 m
    // (`PersonSplit::short_min_length_m`) finds more of them than without, and does not cut
    // found pedestrians into pieces.
    let args = far_args("96");
    let (with, per_object) = pooled(&proxy(&args));
    let mut without_args = args.to_vec();
    without_args.push("--no-short-person");
    let (without, _) = pooled(&proxy(&without_args));
    assert!(
        with > without,
        "short components searched: {with} found, without: {without}"
    );
    assert!(
        per_object <= 1.05,
        "found pedestrians in {per_object} obstacles each"
    );
}

#[test]
fn pedestrians_beside_cars_are_cut_without_the_rests_stray_bits() {
    if !data_present() {
        println!("SKIPPED: no shared data");
        return;
    }
    // Real cut-outs 0.2–1.0 m beside the dev frames' real labelled cars (forward ROI): with
    // the rest's stray bits left out of the person pass's rectangle test
    // (`PersonSplit::stray_window_m`) more are found than with every cell of the rest, and
    // the found ones are not cut into pieces.
    let args = [
        "--roi",
        "0,20,-10,10",
        "--proxy",
        "96",
        "--proxy-beside",
        "car",
        "--proxy-gap",
        "0.2,1.0",
    ];
    let text = proxy(&args);
    // Only car neighbours are drawn (frames without a labelled car give none).
    let kinds: Vec<String> = rows(&text, "adaptive")
        .into_iter()
        .filter(|x| x.0 == "kind")
        .map(|x| x.1)
        .collect();
    assert_eq!(kinds, ["car"], "{text}");
    let (with, per_object) = pooled(&text);
    let mut without_args = args.to_vec();
    without_args.push("--no-person-strays");
    let (without, _) = pooled(&proxy(&without_args));
    assert!(
        with > without,
        "stray bits left out: {with} found, with them: {without}"
    );
    assert!(
        per_object <= 1.05,
        "found pedestrians in {per_object} obstacles each"
    );
}

#[test]
fn proxy_groups_place_a_second_pedestrian_and_bad_names_are_refused() {
    if !data_present() {
        println!("SKIPPED: no shared data");
        return;
    }
    let text = proxy(&["--proxy", "24", "--proxy-beside", "person"]);
    let r = rows(&text, "adaptive");
    let kinds: Vec<&str> = r
        .iter()
        .filter(|x| x.0 == "kind")
        .map(|x| x.1.as_str())
        .collect();
    assert_eq!(kinds, ["person"], "{text}");
    // The companion is a scored neighbour: its column is filled.
    let all = text
        .lines()
        .find(|l| l.starts_with("| adaptive | all | all |"))
        .expect("pooled row");
    let neighbour = all.split('|').map(str::trim).nth(6).unwrap();
    assert!(neighbour.contains("/24 = "), "{all}");
    for bad in [
        ["--proxy-beside", "tree"],
        ["--proxy-side", "above"],
        ["--proxy-sensor", "16"],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
            .args(["eval", "--proxy", "8"])
            .args(bad)
            .output()
            .expect("binary runs");
        assert!(!out.status.success(), "{bad:?} accepted");
    }
}

/// The found pedestrians' classes (the appended `recognised` and `found called` columns)
/// account for every found pedestrian; `--urban-weights` with the embedded blob's own file
/// changes nothing, and a blob of another profile is refused.
#[test]
fn the_found_pedestrians_classes_are_counted_and_the_weights_can_be_swapped() {
    if !data_present() {
        println!("SKIPPED: no shared data");
        return;
    }
    let base = ["--proxy", "48", "--proxy-seed", "7"];
    let a = proxy(&base);
    let l = a
        .lines()
        .find(|l| l.starts_with("| adaptive | all | all |"))
        .expect("pooled row");
    let f: Vec<&str> = l.split('|').map(str::trim).collect();
    let found: usize = f[5].split('/').next().unwrap().parse().unwrap();
    let recognised: usize = f[12].split('/').next().unwrap().parse().unwrap();
    let called: Vec<&str> = f[13].split_whitespace().collect();
    let total: usize = called
        .chunks(2)
        .map(|c| c[1].parse::<usize>().unwrap())
        .sum();
    assert_eq!(total, found, "every found pedestrian has a class: {l}");
    let as_ped = called
        .chunks(2)
        .find(|c| c[0] == "pedestrian")
        .map_or(0, |c| c[1].parse().unwrap());
    assert_eq!(recognised, as_ped, "{l}");
    assert!(
        recognised * 2 > found,
        "most found pedestrians are called so: {l}"
    );
    let urban = concat!(env!("CARGO_MANIFEST_DIR"), "/src/nn/weights_urban.bin");
    let mut with = base.to_vec();
    with.extend(["--urban-weights", urban]);
    assert_eq!(proxy(&with), a, "the embedded blob's own file");
    let offroad = concat!(env!("CARGO_MANIFEST_DIR"), "/src/nn/weights_offroad.bin");
    let out = Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .args(["eval", "--proxy", "8", "--urban-weights", offroad])
        .output()
        .expect("binary runs");
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("not an urban network"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
