//! Table 1: success per algorithm and town, from the stored evaluations.
//!
//! One row per (algorithm, town), the towns being each named town and "generated" (the
//! generated towns' episodes pooled per seed). Columns:
//!
//! - `success_rate`, `ci95`: the paper's success (the fixed-duration drive, see
//!   `profile`), mean over training seeds with the two-level bootstrap interval of `stats`;
//!   `wilson95_pooled`: the Wilson interval of all the cell's episodes pooled.
//! - `navigation_success_rate`, `navigation_ci95`: CoRL2017-style navigation success, the
//!   same statistics over the route-mode episodes.
//! - `route_completion`: mean route completion of the route-mode episodes (mean over seeds).
//! - `mean_speed_kmh`: distance over time of the fixed-duration drives, all seeds (a policy
//!   can fail by crawling as well as by crashing).
//! - `collisions_per_km`, `opposite_lane_fraction`, `offroad_fraction`: infractions of the
//!   fixed-duration drives, totals over every seed's episodes divided by the distance driven.
//! - `seeds`: training seeds with data (1 for the deterministic autopilot); `episodes`:
//!   fixed-duration episodes per seed (summed over towns for "generated").
//!
//! A cell whose evaluations are missing (a stage not run yet) is left empty, never guessed.
//!
//! In the CarRacing study the towns are sets of race tracks and the episodes laps:
//! `success_rate` is lap success (a lap in time without leaving the track), `route_completion`
//! the fraction of the lap driven, and the navigation columns stay empty.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use ocirl_agents::eval::{EvalReport, wilson_interval};
use serde::{Deserialize, Serialize};

use super::profile::{Profile, Study};
use super::run_id::RunId;
use super::stats::{bootstrap_ci95, mean_of_seed_means};
use super::study::{self, AUTOPILOT, Mode};
use ocirl_towns::Town;

/// The town label of the pooled generated towns.
pub const GENERATED: &str = "generated";

/// The paper's Table 1 (CARLA Town1 / Town2), for comparison: (algo, town1, town2).
pub const PAPER: [(&str, f64, f64); 4] = [
    ("a2c", 0.58, 0.48),
    ("bc", 0.64, 0.43),
    ("a2cfd", 0.63, 0.51),
    ("a2cfdoc", 0.71, 0.57),
];

/// One row of Table 1 (module docs for every column).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Row {
    /// "autopilot", "bc", "a2c", "a2cfd", "a2cfdoc".
    pub algo: String,
    /// A named town, or [`GENERATED`].
    pub town: String,
    /// Paper-style success, mean over seeds, 0..1.
    pub success_rate: Option<f64>,
    /// Its 95% bootstrap interval.
    pub ci95: Option<[f64; 2]>,
    /// Wilson 95% interval of the pooled episodes.
    pub wilson95_pooled: Option<[f64; 2]>,
    /// Each seed's paper-style success rate, in seed order.
    pub per_seed: Vec<f64>,
    /// CoRL2017-style navigation success, mean over seeds.
    pub navigation_success_rate: Option<f64>,
    /// Its 95% bootstrap interval.
    pub navigation_ci95: Option<[f64; 2]>,
    /// Mean route completion of the navigation episodes.
    pub route_completion: Option<f64>,
    /// Mean speed of the fixed-duration drives (their distance over their time), km/h.
    #[serde(default)]
    pub mean_speed_kmh: Option<f64>,
    /// Collision events per km of the fixed-duration drives.
    pub collisions_per_km: Option<f64>,
    /// Opposite-lane distance / distance of the fixed-duration drives.
    pub opposite_lane_fraction: Option<f64>,
    /// Off-road distance / distance of the fixed-duration drives.
    pub offroad_fraction: Option<f64>,
    /// Distance of the fixed-duration drives, km, all seeds.
    pub km: f64,
    /// Seeds with data.
    pub seeds: usize,
    /// Fixed-duration episodes per seed.
    pub episodes: usize,
}

/// The rows of the table in order: the autopilot, the profile's algorithms and variants, and
/// the pre-trained networks (`study::table_rows`).
pub fn algos(profile: &Profile) -> Vec<String> {
    study::table_rows(profile)
}

/// The town columns: the named towns, then [`GENERATED`] when the profile has any.
pub fn towns(profile: &Profile) -> Vec<String> {
    let mut v = profile.eval.towns.clone();
    if profile.eval.generated_count > 0 {
        v.push(GENERATED.to_string());
    }
    v
}

/// Builds every row from the evaluations stored under `dir`.
pub fn build(dir: &Path, profile: &Profile) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    for algo in algos(profile) {
        let policies: Vec<String> = if algo == AUTOPILOT {
            vec![AUTOPILOT.to_string()]
        } else {
            profile
                .seeds
                .iter()
                .map(|&s| RunId::of_row(&algo, s).to_string())
                .collect()
        };
        for town in towns(profile) {
            let specs = if town == GENERATED {
                profile.generated_towns()
            } else {
                vec![town.clone()]
            };
            let mut duration = Vec::new();
            let mut navigation = Vec::new();
            for p in &policies {
                duration.push(load_all(dir, p, &specs, study::primary_mode(profile))?);
                navigation.push(load_all(dir, p, &specs, Mode::Navigation)?);
            }
            rows.push(row(&algo, &town, &duration, &navigation, profile));
        }
    }
    Ok(rows)
}

/// The reports of one policy on every town of `specs`; `None` unless all are present.
fn load_all(
    dir: &Path,
    policy: &str,
    specs: &[String],
    mode: Mode,
) -> Result<Option<Vec<EvalReport>>> {
    let mut v = Vec::new();
    for t in specs {
        match study::read_eval(dir, policy, t, mode)? {
            Some(r) => v.push(r),
            None => return Ok(None),
        }
    }
    Ok(Some(v))
}

/// One row from per-seed reports (`None`: that seed's evaluations are missing): `duration`
/// holds the main mode's ([`study::primary_mode`]: the fixed-duration drives, or the laps of
/// the CarRacing study, whose route completion is the lap completed).
pub fn row(
    algo: &str,
    town: &str,
    duration: &[Option<Vec<EvalReport>>],
    navigation: &[Option<Vec<EvalReport>>],
    profile: &Profile,
) -> Row {
    let b = &profile.bootstrap;
    let successes = |per: &[Option<Vec<EvalReport>>], mode: Mode| -> Vec<Vec<f64>> {
        per.iter()
            .flatten()
            .map(|reports| {
                reports
                    .iter()
                    .flat_map(|r| &r.rows)
                    .map(|e| f64::from(u8::from(study::success(profile, mode, e))))
                    .collect()
            })
            .collect()
    };
    let primary = study::primary_mode(profile);
    let d = successes(duration, primary);
    let n = successes(navigation, Mode::Navigation);
    let completed = if primary == Mode::Lap {
        duration
    } else {
        navigation
    };
    let completion: Vec<Vec<f64>> = completed
        .iter()
        .flatten()
        .map(|reports| {
            reports
                .iter()
                .flat_map(|r| &r.rows)
                .map(|e| e.route_completion)
                .collect()
        })
        .collect();
    let all_d: Vec<&EvalReport> = duration.iter().flatten().flatten().collect();
    let km: f64 = all_d.iter().map(|r| r.distance_km).sum();
    let per_km = |f: fn(&EvalReport) -> f64| {
        (km > 0.0).then(|| all_d.iter().map(|r| f(r)).sum::<f64>() / km)
    };
    let (metres, seconds) = all_d
        .iter()
        .flat_map(|r| &r.rows)
        .fold((0.0, 0.0), |(m, t), e| (m + e.distance_m, t + e.time_s));
    let pooled = d.iter().flatten().count();
    let pooled_ok = d.iter().flatten().filter(|&&v| v > 0.5).count();
    // Different rng streams per cell keep cells independent but reproducible.
    let cell_seed = b.seed ^ fnv1a(&format!("{algo}/{town}"));
    Row {
        algo: algo.to_owned(),
        town: town.to_owned(),
        success_rate: mean_of_seed_means(&d),
        ci95: bootstrap_ci95(&d, b.resamples, cell_seed),
        wilson95_pooled: (pooled > 0).then(|| wilson_interval(pooled_ok, pooled)),
        per_seed: d.iter().filter_map(|s| super::stats::mean(s)).collect(),
        navigation_success_rate: mean_of_seed_means(&n),
        navigation_ci95: bootstrap_ci95(&n, b.resamples, cell_seed ^ 1),
        route_completion: mean_of_seed_means(&completion),
        mean_speed_kmh: (seconds > 0.0).then(|| 3.6 * metres / seconds),
        // Totals over distance: collisions, and the footprint-weighted distances.
        collisions_per_km: per_km(|r| r.collisions_per_km * r.distance_km),
        opposite_lane_fraction: per_km(|r| r.opposite_lane_fraction * r.distance_km),
        offroad_fraction: per_km(|r| r.offroad_fraction * r.distance_km),
        km,
        seeds: d.len(),
        episodes: d.first().map_or(0, Vec::len),
    }
}

/// FNV-1a, a stable 64-bit hash (std's hasher may change between releases).
pub fn fnv1a(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

fn pct(v: Option<f64>) -> String {
    v.map_or("—".into(), |v| format!("{:.0}%", 100.0 * v))
}

fn ci(v: Option<[f64; 2]>) -> String {
    v.map_or("—".into(), |[a, b]| {
        format!("{:.0}–{:.0}%", 100.0 * a, 100.0 * b)
    })
}

fn num(v: Option<f64>, digits: usize) -> String {
    v.map_or("—".into(), |v| format!("{v:.digits$}"))
}

/// Display label of a town column.
pub fn town_label(town: &str, profile: &Profile) -> String {
    if town == GENERATED {
        format!("{} generated towns", profile.eval.generated_count)
    } else if profile.study == Study::Carracing {
        let n = Town::expand_spec(town).map_or(0, |v| v.len());
        let what = if town == profile.train_town {
            "training"
        } else {
            "held-out"
        };
        format!("{n} {what} tracks `{town}`")
    } else {
        town.to_owned()
    }
}

/// The table as markdown: the paper-style summary (success with its interval per algorithm
/// and town, the paper's CARLA numbers beside it), then every column per row.
pub fn to_markdown(rows: &[Row], profile: &Profile) -> String {
    if profile.study == Study::Carracing {
        return laps_markdown(rows, profile);
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "**Success rate** (paper §6.3: a {:.0} s drive without a blocking collision, at a mean \
         speed of at least {} km/h; mean over training seeds, 95% bootstrap interval over seeds \
         and episodes)\n",
        profile.eval.duration_s, profile.eval.min_speed_kmh
    );
    let paper = |algo: &str| {
        PAPER.iter().find(|p| p.0 == algo).map_or("—".into(), |p| {
            format!("{:.0}% / {:.0}%", p.1 * 100.0, p.2 * 100.0)
        })
    };
    summary(
        &mut s,
        rows,
        profile,
        Some(("paper (CARLA Town1 / Town2)", &paper)),
    );
    let _ = writeln!(
        s,
        "\n**All columns** (navigation = CoRL2017-style: goal reached in time; infractions from \
         the fixed-duration drives)\n"
    );
    let _ = writeln!(
        s,
        "| algorithm | town | success | 95% CI | Wilson (pooled) | navigation | 95% CI | route \
         completion | mean speed | collisions/km | opposite lane | off road | km | seeds | \
         episodes/seed |"
    );
    let _ = writeln!(
        s,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.1} | {} | {} |",
            r.algo,
            town_label(&r.town, profile),
            pct(r.success_rate),
            ci(r.ci95),
            ci(r.wilson95_pooled),
            pct(r.navigation_success_rate),
            ci(r.navigation_ci95),
            pct(r.route_completion),
            r.mean_speed_kmh
                .map_or("—".into(), |v| format!("{v:.1} km/h")),
            num(r.collisions_per_km, 2),
            r.opposite_lane_fraction
                .map_or("—".into(), |v| format!("{:.1}%", 100.0 * v)),
            r.offroad_fraction
                .map_or("—".into(), |v| format!("{:.1}%", 100.0 * v)),
            r.km,
            r.seeds,
            r.episodes
        );
    }
    s
}

/// A last column of the summary table: its header, and each algorithm's cell.
type ExtraColumn<'a> = (&'a str, &'a dyn Fn(&str) -> String);

/// The summary table: success with its interval per algorithm (rows) and town (columns), and
/// an extra last column (its header and each algorithm's cell) when given.
fn summary(s: &mut String, rows: &[Row], profile: &Profile, extra: Option<ExtraColumn<'_>>) {
    let towns = towns(profile);
    let _ = write!(s, "| algorithm |");
    for t in &towns {
        let _ = write!(s, " {} |", town_label(t, profile));
    }
    let n = towns.len() + usize::from(extra.is_some());
    match extra {
        Some((header, _)) => {
            let _ = writeln!(s, " {header} |");
        }
        None => {
            let _ = writeln!(s);
        }
    }
    let _ = writeln!(s, "|---|{}", "---|".repeat(n));
    for algo in algos(profile) {
        let _ = write!(s, "| {algo} |");
        for t in &towns {
            let r = rows.iter().find(|r| r.algo == algo && &r.town == t);
            let cell = r.map_or("—".to_string(), |r| {
                format!("{} ({})", pct(r.success_rate), ci(r.ci95))
            });
            let _ = write!(s, " {cell} |");
        }
        match extra {
            Some((_, cell)) => {
                let _ = writeln!(s, " {} |", cell(&algo));
            }
            None => {
                let _ = writeln!(s);
            }
        }
    }
}

/// The CarRacing study's table as markdown: lap success with its interval per algorithm and
/// set of tracks, then every column that means something for laps.
fn laps_markdown(rows: &[Row], profile: &Profile) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "**Lap success** (one lap from a seeded start, back at the start within the time limit \
         without leaving the track; mean over training seeds, 95% bootstrap interval over seeds \
         and laps)\n"
    );
    summary(&mut s, rows, profile, None);
    let _ = writeln!(
        s,
        "\n**All columns** (lap completed = the fraction of the lap driven, CarRacing's tiles; \
         off road = the footprint-weighted share of distance off the track)\n"
    );
    let _ = writeln!(
        s,
        "| algorithm | tracks | success | 95% CI | Wilson (pooled) | lap completed | mean speed \
         | off road | km | seeds | laps/seed |\n|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | `{}` | {} | {} | {} | {} | {} | {} | {:.1} | {} | {} |",
            r.algo,
            r.town,
            pct(r.success_rate),
            ci(r.ci95),
            ci(r.wilson95_pooled),
            pct(r.route_completion),
            r.mean_speed_kmh
                .map_or("—".into(), |v| format!("{v:.1} km/h")),
            r.offroad_fraction
                .map_or("—".into(), |v| format!("{:.1}%", 100.0 * v)),
            r.km,
            r.seeds,
            r.episodes
        );
    }
    s
}

/// The rows as CSV (header, then one line per row; intervals as `_lo`/`_hi` columns; empty
/// cells for missing values; rates with 6 decimals, `km` with 4).
pub fn to_csv(rows: &[Row]) -> String {
    let lines: Vec<CsvRow<'_>> = rows.iter().map(CsvRow::from).collect();
    ocirl_agents::csvio::table(&CsvRow::from(&Row::default()), &lines)
}

/// One line of `table1.csv`: the header is these field names.
#[derive(Serialize)]
struct CsvRow<'a> {
    algo: &'a str,
    town: &'a str,
    success_rate: Fixed<6>,
    ci95_lo: Fixed<6>,
    ci95_hi: Fixed<6>,
    wilson95_lo: Fixed<6>,
    wilson95_hi: Fixed<6>,
    navigation_success_rate: Fixed<6>,
    navigation_ci95_lo: Fixed<6>,
    navigation_ci95_hi: Fixed<6>,
    route_completion: Fixed<6>,
    mean_speed_kmh: Fixed<6>,
    collisions_per_km: Fixed<6>,
    opposite_lane_fraction: Fixed<6>,
    offroad_fraction: Fixed<6>,
    km: Fixed<4>,
    seeds: usize,
    episodes: usize,
}

impl<'a> From<&'a Row> for CsvRow<'a> {
    fn from(r: &'a Row) -> Self {
        let lo = |v: Option<[f64; 2]>| Fixed(v.map(|c| c[0]));
        let hi = |v: Option<[f64; 2]>| Fixed(v.map(|c| c[1]));
        CsvRow {
            algo: &r.algo,
            town: &r.town,
            success_rate: Fixed(r.success_rate),
            ci95_lo: lo(r.ci95),
            ci95_hi: hi(r.ci95),
            wilson95_lo: lo(r.wilson95_pooled),
            wilson95_hi: hi(r.wilson95_pooled),
            navigation_success_rate: Fixed(r.navigation_success_rate),
            navigation_ci95_lo: lo(r.navigation_ci95),
            navigation_ci95_hi: hi(r.navigation_ci95),
            route_completion: Fixed(r.route_completion),
            mean_speed_kmh: Fixed(r.mean_speed_kmh),
            collisions_per_km: Fixed(r.collisions_per_km),
            opposite_lane_fraction: Fixed(r.opposite_lane_fraction),
            offroad_fraction: Fixed(r.offroad_fraction),
            km: Fixed(Some(r.km)),
            seeds: r.seeds,
            episodes: r.episodes,
        }
    }
}

/// A number with `N` decimals in a CSV cell; `None` is an empty cell.
struct Fixed<const N: usize>(Option<f64>);

impl<const N: usize> Serialize for Fixed<N> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.0 {
            Some(v) => s.collect_str(&format_args!("{v:.N$}")),
            None => s.serialize_none(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ocirl_agents::eval::EpisodeRow;

    fn episode(
        i: usize,
        success: bool,
        completion: f64,
        distance_m: f64,
        collisions: u32,
    ) -> EpisodeRow {
        EpisodeRow {
            episode: i,
            seed: i as u64,
            kind: "navigation".into(),
            success,
            end_reason: if success { "time_limit" } else { "collision" }.into(),
            route_length_m: 500.0,
            route_completion: completion,
            distance_m,
            time_s: 60.0,
            steps: 1200,
            collisions,
            blocking_collision: !success,
            opposite_lane_m: 0.0,
            offroad_m: distance_m * 0.1,
            reward: 1.0,
            mean_speed_kmh: distance_m / 60.0 * 3.6,
        }
    }

    fn report(rows: Vec<EpisodeRow>) -> EvalReport {
        EvalReport::from_rows("p".into(), "town1".into(), "f".into(), 0, rows)
    }

    #[test]
    fn a_row_by_hand() {
        let mut profile = Profile::quick();
        profile.bootstrap.resamples = 500;
        // Seed A: 3 of 4 succeed, 1 km each, one collision in total over 4 km.
        let a = report(vec![
            episode(0, true, 1.0, 1000.0, 0),
            episode(1, true, 1.0, 1000.0, 0),
            episode(2, true, 1.0, 1000.0, 1),
            episode(3, false, 0.5, 1000.0, 0),
        ]);
        // Seed B: 1 of 2 succeed, 0.5 km each, 3 collisions over 1 km.
        let b = report(vec![
            episode(0, true, 0.2, 500.0, 1),
            episode(1, false, 0.4, 500.0, 2),
        ]);
        let d = vec![Some(vec![a.clone()]), Some(vec![b.clone()])];
        let r = row("bc", "town1", &d, &d, &profile);
        // Mean over seeds: (0.75 + 0.5) / 2 = 0.625 (pooled would be 4/6).
        assert!((r.success_rate.unwrap() - 0.625).abs() < 1e-12);
        assert_eq!(r.per_seed, vec![0.75, 0.5]);
        assert!((r.navigation_success_rate.unwrap() - 0.625).abs() < 1e-12);
        // Route completion: seed A (1 + 1 + 1 + 0.5) / 4 = 0.875, seed B 0.3 -> 0.5875.
        assert!((r.route_completion.unwrap() - 0.5875).abs() < 1e-12);
        // Collisions: 4 events over 5 km.
        assert!((r.collisions_per_km.unwrap() - 0.8).abs() < 1e-12);
        assert!((r.offroad_fraction.unwrap() - 0.1).abs() < 1e-12);
        assert!((r.km - 5.0).abs() < 1e-12);
        assert_eq!((r.seeds, r.episodes), (2, 4));
        assert_eq!(r.wilson95_pooled, Some(wilson_interval(4, 6)));
        let [lo, hi] = r.ci95.unwrap();
        assert!(lo < 0.625 && 0.625 < hi);
        // A missing seed is left out, not counted as a failure.
        let r1 = row(
            "bc",
            "town1",
            &[Some(vec![a]), None],
            &[None, None],
            &profile,
        );
        assert_eq!(r1.success_rate, Some(0.75));
        assert_eq!(r1.seeds, 1);
        assert_eq!(r1.navigation_success_rate, None);
        assert_eq!(r1.route_completion, None);
        // Nothing at all: empty cells.
        let r0 = row("bc", "town1", &[None], &[None], &profile);
        assert_eq!(
            (r0.success_rate, r0.ci95, r0.collisions_per_km),
            (None, None, None)
        );
        let md = to_markdown(std::slice::from_ref(&r0), &profile);
        assert!(md.contains("—"));
        // The summary's header, separator and the row after the autopilot's.
        let summary = |md: &str| -> [String; 3] {
            let lines: Vec<&str> = md.lines().collect();
            let at = lines.iter().position(|l| l.starts_with("| algorithm |"));
            let at = at.expect("a summary table");
            [lines[at], lines[at + 1], lines[at + 3]].map(String::from)
        };
        // A column per town and the paper's, a row per algorithm.
        assert_eq!(
            summary(&md),
            [
                "| algorithm | town1 | town2 | 20 generated towns | paper (CARLA Town1 / Town2) |",
                "|---|---|---|---|---|",
                "| bc | — (—) | — | — | 64% / 43% |",
            ]
        );
        // The CarRacing study's has no paper column.
        assert_eq!(
            summary(&to_markdown(&[], &Profile::carracing_quick())),
            [
                "| algorithm | 8 training tracks `track:0..8` | 10 held-out tracks `track:1000..1010` |",
                "|---|---|---|",
                "| bc | — | — |",
            ]
        );
        let csv = to_csv(&[r, r0]);
        assert_eq!(csv.lines().count(), 3);
        assert!(
            csv.lines()
                .nth(1)
                .unwrap()
                .starts_with("bc,town1,0.625000,")
        );
        assert!(csv.lines().nth(2).unwrap().starts_with("bc,town1,,,"));
    }

    #[test]
    fn standing_still_is_not_a_successful_drive() {
        let profile = Profile::quick();
        // The sim calls a drive that never collided a success, even at 0 km/h.
        let still = report(vec![
            episode(0, true, 0.0, 0.0, 0),
            episode(1, true, 1.0, 400.0, 0),
        ]);
        let d = vec![Some(vec![still.clone()])];
        let r = row("a2c", "town1", &d, &d, &profile);
        assert_eq!(r.success_rate, Some(0.5), "duration mode needs >= 10 km/h");
        assert_eq!(
            r.navigation_success_rate,
            Some(1.0),
            "navigation is the sim's own"
        );
    }

    #[test]
    fn fnv1a_is_stable() {
        assert_eq!(fnv1a(""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a("a"), 0xaf63_dc4c_8601_ec8c);
    }
}
