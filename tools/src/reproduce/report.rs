//! `report.md`: what was run (the exact command, the profile, versions, the machine), how long
//! it took, Table 1 and the figures, and how every number is defined.

use std::fmt::Write as _;

use super::learners::TrustSummary;
use super::profile::{Override, Profile, Study};
use super::stages::{State, format_secs};
use super::table1::Row;

/// What the report is built from.
pub struct ReportInput<'a> {
    /// The command line, as typed (program name first).
    pub command: &'a [String],
    /// The profile in effect.
    pub profile: &'a Profile,
    /// The runner's state (stages, sessions).
    pub state: &'a State,
    /// Table 1 as markdown.
    pub table_md: &'a str,
    /// Table 1's rows (for the per-seed table).
    pub rows: &'a [Row],
    /// What each A2CfDoC run's trust region decided.
    pub trust: &'a [TrustSummary],
    /// The figure files written, relative to the folder.
    pub figures: &'a [String],
    /// The libtorch version, if it could be read.
    pub libtorch: Option<String>,
}

/// Shell-quotes one argument when it needs it.
fn quote(a: &str) -> String {
    if !a.is_empty()
        && a.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./:=,+@%".contains(c))
    {
        a.to_owned()
    } else {
        format!("'{}'", a.replace('\'', r"'\''"))
    }
}

/// Each seed's paper-style success, per algorithm and town: how far apart the seeds are.
fn per_seed(s: &mut String, rows: &[Row]) {
    let rows: Vec<&Row> = rows.iter().filter(|r| r.per_seed.len() > 1).collect();
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "**Per training seed** (paper-style success of each seed's policy, seeds in order)\n"
    );
    let _ = writeln!(s, "| algorithm | town | per seed |\n|---|---|---|");
    for r in rows {
        let v: Vec<String> = r
            .per_seed
            .iter()
            .map(|x| format!("{:.0}%", 100.0 * x))
            .collect();
        let _ = writeln!(s, "| {} | {} | {} |", r.algo, r.town, v.join(", "));
    }
    let _ = writeln!(s);
}

/// Each A2CfDoC run's trust-region checks: whether the final Expert is still the
/// pre-trained network (no check accepted) or which Explorer it took.
fn trust_region(s: &mut String, trust: &[TrustSummary]) {
    if trust.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "## A2CfDoC's trust region\n\nEvery check compares the Explorer's and the Expert's \
         return over the window (`runs/ID/checks.csv`); on accept the Expert takes the \
         Explorer's weights. A run that accepted none ends with its pre-trained network as the \
         Expert, which is then what Table 1 evaluates.\n"
    );
    let _ = writeln!(
        s,
        "| run | checks | accepted | first accepted at (env steps) |\n|---|---|---|---|"
    );
    for t in trust {
        let first = t
            .first_accepted
            .map_or_else(|| "—".to_string(), |x| x.to_string());
        let _ = writeln!(s, "| {} | {} | {} | {first} |", t.run, t.checks, t.accepted);
    }
    let _ = writeln!(s);
}

/// How the towns study's numbers are defined.
fn towns_definitions(s: &mut String, p: &Profile) {
    let _ = writeln!(
        s,
        "- **Success (paper §6.3)**: the sim's duration mode, a {:.0} s drive along a long \
         sampled navigation route; a success when the time is up (or the sampled route ran \
         out) without a blocking collision; leaving the road past the grace period, turning \
         backwards or leaving the route also fail it (stricter than the paper's wording), and so \
         does a mean speed below {} km/h (a car standing still never collides: the sim's \
         duration mode alone counts it a success).",
        p.eval.duration_s, p.eval.min_speed_kmh
    );
    let _ = writeln!(
        s,
        "- **Navigation (CoRL2017 style)**: route mode, straight / one-turn / navigation routes \
         in turn, success = the goal reached within the time limit (route length at 10 km/h \
         plus 10 s)."
    );
    let _ = writeln!(
        s,
        "- **Intervals**: mean over training seeds of each seed's success rate; 95% two-level \
         percentile bootstrap ({} resamples, ChaCha8 seed {}), drawing seeds, then each drawn \
         seed's episodes, with replacement. `table1.json` also has the Wilson interval of the \
         pooled episodes (a bootstrap interval collapses when every episode succeeded).",
        p.bootstrap.resamples, p.bootstrap.seed
    );
    let _ = writeln!(
        s,
        "- **Episodes**: {} per named town ({}), {} on each of {} generated towns `seed:{}` .. \
         `seed:{}` (never trained on; disjoint from the autopilot's tuning towns seed:1000..1005 \
         and its bar seed:2000..2019); evaluation seed {} (episodes reset in the evaluation \
         half of the seed space, bit 63 set, so never a training episode).",
        p.eval.episodes,
        p.eval.towns.join(", "),
        p.eval.generated_episodes,
        p.eval.generated_count,
        p.eval.generated_first,
        (p.eval.generated_first + p.eval.generated_count).saturating_sub(1),
        p.eval.seed
    );
    let _ = writeln!(
        s,
        "- **Infractions**: collision events (contact after a step without) per km, and the \
         footprint-weighted share of distance in the opposite lane and off road, over the \
         fixed-duration drives."
    );
}

/// How the CarRacing study's numbers are defined.
fn carracing_definitions(s: &mut String, p: &Profile) {
    let _ = writeln!(
        s,
        "- **Lap success**: the sim's lap episode (`episode.kind = lap`) on a race track \
         (`track:N`, generated like CarRacing-v0's): one lap from a start the episode's seed \
         draws, a success when the car is back at the start within the time limit (the lap at \
         10 km/h plus 10 s) without having left the track (leaving it, or turning back, ends \
         the lap with eq. 9's -2)."
    );
    let _ = writeln!(
        s,
        "- **Lap completed**: the fraction of the lap driven before the episode ended \
         (CarRacing's share of tiles visited)."
    );
    let _ = writeln!(
        s,
        "- **Intervals**: mean over training seeds of each seed's lap success; 95% two-level \
         percentile bootstrap ({} resamples, ChaCha8 seed {}), drawing seeds, then each drawn \
         seed's laps, with replacement; `table1.json` also has the Wilson interval of the \
         pooled laps.",
        p.bootstrap.resamples, p.bootstrap.seed
    );
    let _ = writeln!(
        s,
        "- **Tracks**: training on `{}` (demonstrations and every training episode); {} laps on \
         each set of {}, one lap per track in turn, evaluation seed {} (laps start in the \
         evaluation half of the seed space, bit 63 set, so never a training episode). Held-out \
         tracks are never trained on nor tuned on (development used `track:1000..1100`).",
        p.train_town,
        p.eval.episodes,
        p.eval
            .towns
            .iter()
            .map(|t| format!("`{t}`"))
            .collect::<Vec<_>>()
            .join(", "),
        p.eval.seed
    );
    let _ = writeln!(
        s,
        "- **Demonstrations**: {} laps of the autopilot with CARLA-style steering noise on the \
         training tracks (the paper recorded a human driver in CarRacing-v0).",
        p.collect.episodes
    );
    let _ = writeln!(
        s,
        "- **Env**: `{}`.",
        p.env
            .iter()
            .map(Override::as_str)
            .collect::<Vec<_>>()
            .join("`, `")
    );
}

/// The report's markdown.
pub fn render(input: &ReportInput<'_>) -> String {
    let p = input.profile;
    let st = input.state;
    let mut s = String::new();
    let half = match p.study {
        Study::Towns => "the towns study (the paper's CARLA half)",
        Study::Carracing => "the CarRacing study (the paper's CarRacing-v0 half, on race tracks)",
    };
    let _ = writeln!(
        s,
        "# ocirl reproduction: Fenjiro & Benbrahim (2019), {half}, profile `{}`\n",
        p.name
    );
    let cmd: Vec<String> = input.command.iter().map(|a| quote(a)).collect();
    let _ = writeln!(s, "Command:\n\n```sh\n{}\n```\n", cmd.join(" "));
    // Wall time.
    let total: f64 = st.sessions.iter().map(|x| x.wall_s).sum();
    let by = |prefix: &str| -> (usize, f64) {
        let v: Vec<f64> = st
            .stages
            .iter()
            .filter(|(k, _)| k.starts_with(prefix))
            .map(|(_, r)| r.wall_s)
            .collect();
        (v.len(), v.iter().sum())
    };
    let _ = writeln!(s, "## Cost\n");
    let _ = writeln!(
        s,
        "Wall time {} over {} invocation{} ({} stages done). Stage time summed over workers \
         ({} at a time):\n",
        format_secs(total),
        st.sessions.len(),
        if st.sessions.len() == 1 { "" } else { "s" },
        st.stages.len(),
        p.workers()
    );
    let _ = writeln!(s, "| stages | count | summed wall time |\n|---|---|---|");
    for (name, prefix) in [
        ("collection", "collect"),
        ("training", "train/"),
        ("evaluation", "eval/"),
    ] {
        let (n, t) = by(prefix);
        let _ = writeln!(s, "| {name} | {n} | {} |", format_secs(t));
    }
    let _ = writeln!(s);
    // Results.
    let heading = match p.study {
        Study::Towns => "Table 1",
        Study::Carracing => "Lap success on race tracks",
    };
    let _ = writeln!(s, "## {heading}\n\n{}", input.table_md);
    per_seed(&mut s, input.rows);
    trust_region(&mut s, input.trust);
    let _ = writeln!(s, "## Figures\n");
    for f in input.figures {
        let _ = writeln!(s, "![{f}]({f})\n");
    }
    // Definitions.
    let _ = writeln!(s, "## What the numbers mean\n");
    match p.study {
        Study::Towns => towns_definitions(&mut s, p),
        Study::Carracing => carracing_definitions(&mut s, p),
    }
    let _ = writeln!(s);
    // Versions.
    let _ = writeln!(s, "## Versions and machine\n");
    let _ = writeln!(s, "- ocirl {}", env!("CARGO_PKG_VERSION"));
    let _ = writeln!(s, "- {}", env!("OCIRL_RUSTC_VERSION"));
    let _ = writeln!(
        s,
        "- libtorch {}",
        input
            .libtorch
            .as_deref()
            .unwrap_or("(version not readable)")
    );
    let _ = writeln!(
        s,
        "- {} cores available, {} workers, {} {}",
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        p.workers(),
        std::env::consts::OS,
        std::env::consts::ARCH
    );
    let _ = writeln!(
        s,
        "- build: {}",
        if cfg!(debug_assertions) {
            "dev profile (`tools/run.sh`'s: sim, towns, vehicles and agents at opt-level 3, \
             dependencies at 3, the rest at 1)"
        } else {
            "release"
        }
    );
    let _ = writeln!(s, "\n## Profile\n\n```toml\n{}```", p.to_toml());
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoting_keeps_plain_arguments_and_quotes_the_rest() {
        assert_eq!(quote("--set"), "--set");
        assert_eq!(quote("eval.episodes=3"), "eval.episodes=3");
        assert_eq!(quote("a b"), "'a b'");
        assert_eq!(quote("algos=[]"), "'algos=[]'");
        assert_eq!(quote("it's"), r"'it'\''s'");
        assert_eq!(quote(""), "''");
    }
}
