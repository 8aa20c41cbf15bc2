//! The default layout ocirl sends with every Rerun recording (its blueprint): without one the
//! viewer builds an automatic grid of a small 3D view and a handful of single-line plots picked
//! from the ~30 series, mixed across episodes, on the `sim_time` timeline that runs the
//! episodes end to end.
//!
//! The blueprint has one tab per recorded episode (the first [`MAX_EPISODE_TABS`]), each:
//!
//! ```text
//! +------------------------------+----------------------+
//! |                              | reward terms         |
//! |  3D: the town's road surface,| actions              |
//! |  lines and this episode's    | speed and progress   |
//! |  car, rays and route; the    | events (text log)    |
//! |  camera follows the car      | raster (if rendered) |
//! +------------------------------+----------------------+
//! ```
//!
//! and a legend tab. Props (buildings up to ~30 m that hide the car) stay in the recording
//! but out of the 3D view; tick `town/<name>/props` in the viewer's blueprint panel to show
//! them. The time panel opens on `episode_time`, each episode's own clock, so a tab plays
//! its episode from 0 (the views of a tab only query that episode's entities); a training
//! recording's on `env_steps`, for its first tab, the learning curves (a plot's x axis is the
//! time panel's timeline: switch it to `episode_time` for the episode tabs). The blueprint,
//! selection and time panels open collapsed, so the views get the window.
//!
//! The Rust SDK's builder ([`rerun::blueprint`]) cannot set a 3D view's eye, so the
//! blueprint store is written here from the same archetypes: containers at
//! `container/<uuid>`, views at `view/<uuid>` (with `ViewContents` and `EyeControls3D`
//! below), the root in `viewport`, the timeline in `time_panel`. Ids are derived from a
//! counter, so the same recording gets the same blueprint.

use rerun::external::re_log_types::{BlueprintActivationCommand, LogMsg};
use rerun::external::re_sdk_types::blueprint::archetypes as bp;
use rerun::external::re_sdk_types::blueprint::components::{
    ContainerKind, IncludedContent, PanelState, PlayState, QueryExpression, RootContainer,
    ViewClass,
};
use rerun::external::re_types_core::datatypes::TimeRange;
use rerun::{RecordingStream, RecordingStreamBuilder, RecordingStreamResult};

use crate::rerun_log::APP_ID;

/// Episodes that get a tab; later ones stay in the recording, reachable from the entity
/// tree (a 100-episode evaluation would otherwise open with 100 tabs).
pub const MAX_EPISODE_TABS: usize = 24;

/// What the blueprint shows of one episode.
#[derive(Debug, Clone)]
pub struct EpisodeTab {
    /// Its entity root, `episodes/<label>`.
    pub root: String,
    /// The tab's title.
    pub title: String,
    /// Where the car starts (x, y, m) and its heading (rad), for the first camera pose.
    pub start: [f64; 3],
    /// Whether the episode logs a raster image.
    pub raster: bool,
    /// For one of A2CfDoC's twin drives, whose: `"explorer"` or `"expert"`.
    pub agent: Option<&'static str>,
}

/// One of A2CfDoC's trust checks: the two agents' drives of the same episode.
#[derive(Debug, Clone)]
pub struct TwinTab {
    /// The tab's title ("trust check 3: accepted").
    pub title: String,
    /// The Explorer's drive.
    pub explorer: EpisodeTab,
    /// The Expert's drive.
    pub expert: EpisodeTab,
}

/// Trust checks that get a twin tab (the first ones; the rest stay in the entity tree and
/// in the `trust checks` log).
pub const MAX_TWIN_TABS: usize = 12;

/// The legend, logged as a text document at [`LEGEND_ENTITY`].
pub const LEGEND: &str = "\
# ocirl recording

**3D view** (x forward, y left, z up, metres): grey = the road surface (lanes, darker \
junctions), light = sidewalks, white lines = lane markings, orange = curbs, yellow = junction \
outlines, blue box = the car, cyan line = the episode's route, **green rays = lane sensor** \
(hits as dots on lane boundaries), **red rays = obstacle sensor** (hits on props and curbs). \
Buildings and poles are in `town/<name>/props`, hidden by default: tick them in the blueprint \
panel.

**Plots**, per episode: every term of eq. 10 and eq. 9 (`reward/<term>`, `reward/total` = the \
step's reward), the applied action (steer and throttle/brake in [-1, 1]), speed (km/h) and \
route progress (%).

**Events**: start, collisions (impulse, N s), lane invasions, leaving the road, the end and a \
summary.

**Timelines**: `episode_time` (s, each episode from 0; the default) and `sim_time` (s, the \
episodes one after another) for the episodes; `env_steps` and `updates` for a training run's \
learning curves and trust checks (a training recording opens on `env_steps`; switch the time \
panel to `episode_time` to play its episodes). Each plot's x axis is the time panel's timeline.
";

/// Entity of the legend document.
pub const LEGEND_ENTITY: &str = "legend";

/// Sends the default blueprint for `towns` (their entity roots, `town/<name>`) and
/// `episodes` to `rec`, activating it and making it the default for ocirl's recordings; with
/// `training`, a first tab shows the learning curves ([`crate::rerun_log::CurveLogger`]), then
/// a tab per A2CfDoC trust check in `twins`.
pub fn send(
    rec: &RecordingStream,
    towns: &[String],
    episodes: &[EpisodeTab],
    training: bool,
    twins: &[TwinTab],
) -> RecordingStreamResult<()> {
    let (bp_rec, storage) = RecordingStreamBuilder::new(APP_ID).blueprint().memory()?;
    // The viewer identifies blueprint data by this timeline.
    bp_rec.set_time_sequence("blueprint", 0);
    let mut ids = Ids::default();
    let mut tabs = Vec::new();
    if training {
        tabs.push(training_tab(&bp_rec, &mut ids)?);
    }
    for twin in twins.iter().take(MAX_TWIN_TABS) {
        tabs.push(twin_tab(&bp_rec, &mut ids, towns, twin)?);
    }
    for ep in episodes.iter().take(MAX_EPISODE_TABS) {
        tabs.push(episode_tab(&bp_rec, &mut ids, towns, ep)?);
    }
    let legend = view(
        &bp_rec,
        &mut ids,
        "TextDocument",
        "legend",
        "/",
        &[format!("/{LEGEND_ENTITY}")],
    )?;
    tabs.push(legend);
    let root = container(&bp_rec, &mut ids, ContainerKind::Tabs, None, &tabs, None)?;
    bp_rec.log(
        "viewport",
        &bp::ViewportBlueprint::new()
            .with_root_container(RootContainer(root.uuid.into()))
            .with_auto_layout(false)
            .with_auto_views(false),
    )?;
    // The views get the window: the blueprint and selection panels start folded away (one
    // click opens them), the time panel as its one-line scrubber.
    for panel in ["blueprint_panel", "selection_panel"] {
        bp_rec.log(
            panel,
            &bp::PanelBlueprint::new().with_state(PanelState::Collapsed),
        )?;
    }
    // A view plots against the time panel's timeline: a training recording opens on its
    // learning curves (`env_steps`), anything else on the episodes' own clock.
    bp_rec.log(
        "time_panel",
        &bp::TimePanelBlueprint::new()
            .with_timeline(if training {
                "env_steps"
            } else {
                "episode_time"
            })
            .with_state(PanelState::Collapsed),
    )?;
    if training {
        // At the newest row: a live run shows its curves as they come, a file all of them
        // (playing from 0 would draw them step by step). Static, as the viewer keeps it.
        bp_rec.log_static(
            "time_panel",
            &bp::TimePanelBlueprint::update_fields().with_play_state(PlayState::Following),
        )?;
    }
    let msgs: Vec<LogMsg> = storage.take();
    let Some(blueprint_id) = msgs.first().map(|m| m.store_id().clone()) else {
        return Ok(());
    };
    rec.send_blueprint(
        msgs,
        BlueprintActivationCommand {
            blueprint_id,
            make_active: true,
            make_default: true,
        },
    );
    Ok(())
}

/// A container or view of the blueprint: its path in the blueprint store and its id.
struct Item {
    path: String,
    uuid: [u8; 16],
}

/// Deterministic UUIDs, one per item: a counter and the item's role (its class or kind and
/// its name). The viewer keeps a view's state (camera, zoom) by its id, across recordings and
/// across runs of the viewer, so a counter alone would hand an eval recording's 3D view the
/// state of a training recording's plot that had the same number ("Failed to downcast view's
/// state"); views with the same role share state, which is what they would want anyway.
#[derive(Default)]
struct Ids(u64);

impl Ids {
    fn next(&mut self, role: &str) -> [u8; 16] {
        self.0 += 1;
        let mut b = [0u8; 16];
        // "0c1e..." (ocirl), 48 bits of the role's hash, RFC 4122 version 4 / variant bits,
        // then the counter.
        let h = fnv1a(role.as_bytes()).to_be_bytes();
        b[..2].copy_from_slice(&[0x0c, 0x1e]);
        b[2..8].copy_from_slice(&h[..6]);
        b[8..16].copy_from_slice(&self.0.to_be_bytes());
        b[6] = 0x40 | (b[6] & 0x0f);
        b[8] |= 0x80;
        b
    }
}

/// FNV-1a, 64 bits: a hash that is the same on every build and platform.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &x| {
        (h ^ u64::from(x)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// `bytes` as a hyphenated UUID.
fn uuid_text(b: &[u8; 16]) -> String {
    let h: String = b.iter().map(|x| format!("{x:02x}")).collect();
    format!(
        "{}-{}-{}-{}-{}",
        &h[0..8],
        &h[8..12],
        &h[12..16],
        &h[16..20],
        &h[20..32]
    )
}

/// Logs a view of `class` ("3D", "TimeSeries", "TextLog", ...) named `name`, rooted at
/// `origin`, showing `contents` (query expressions).
fn view(
    rec: &RecordingStream,
    ids: &mut Ids,
    class: &str,
    name: &str,
    origin: &str,
    contents: &[String],
) -> RecordingStreamResult<Item> {
    let uuid = ids.next(&format!("view {class} {name}"));
    let path = format!("view/{}", uuid_text(&uuid));
    rec.log(
        format!("{path}/ViewContents"),
        &bp::ViewContents::new(contents.iter().map(|q| QueryExpression(q.as_str().into()))),
    )?;
    rec.log(
        path.as_str(),
        &bp::ViewBlueprint::new(ViewClass(class.into()))
            .with_display_name(name)
            .with_space_origin(origin),
    )?;
    if class == "TimeSeries" {
        // The whole run or episode on the x axis: the viewer's default shows only the time
        // cursor +-1000 on a sequence timeline longer than 2000 (env steps) and +-30 s on a
        // clock longer than a minute.
        rec.log(
            format!("{path}/TimeAxis"),
            &bp::TimeAxis::new().with_view_range(TimeRange::EVERYTHING),
        )?;
    }
    Ok(Item { path, uuid })
}

/// Logs a container of `kind` holding `items` (with `shares` of its width or height).
fn container(
    rec: &RecordingStream,
    ids: &mut Ids,
    kind: ContainerKind,
    name: Option<&str>,
    items: &[Item],
    shares: Option<&[f32]>,
) -> RecordingStreamResult<Item> {
    let uuid = ids.next(&format!("container {kind:?} {}", name.unwrap_or("")));
    let path = format!("container/{}", uuid_text(&uuid));
    let mut arch = bp::ContainerBlueprint::new(kind).with_contents(
        items
            .iter()
            .map(|i| IncludedContent(i.path.as_str().into())),
    );
    if let Some(name) = name {
        arch = arch.with_display_name(name);
    }
    if let Some(shares) = shares {
        arch = match kind {
            ContainerKind::Vertical => arch.with_row_shares(shares.iter().copied()),
            _ => arch.with_col_shares(shares.iter().copied()),
        };
    }
    rec.log(path.as_str(), &arch)?;
    Ok(Item { path, uuid })
}

/// The series of a run's rows: `policy` (BC, A2C, A2CfD, A2CfDoC's pre-training), A2CfDoC's
/// `explorer` and `expert`.
const SERIES: [&str; 3] = ["policy", "explorer", "expert"];

/// The learning curves' tab: returns, success rates, losses and throughput over env steps,
/// every series (A2CfDoC's Explorer and Expert side by side) in each plot, and the trust
/// checks' events.
fn training_tab(rec: &RecordingStream, ids: &mut Ids) -> RecordingStreamResult<Item> {
    // Entity filters have no wildcard inside a path, so each series is named.
    let plot = |rec: &RecordingStream, ids: &mut Ids, name: &str, leaves: &[&str]| {
        let q: Vec<String> = SERIES
            .iter()
            .flat_map(|s| leaves.iter().map(move |l| format!("/training/{s}/{l}")))
            .collect();
        view(rec, ids, "TimeSeries", name, "/", &q)
    };
    let left = vec![
        plot(
            rec,
            ids,
            "return (training window, evaluation)",
            &["episode_return", "eval_return"],
        )?,
        plot(
            rec,
            ids,
            "success (%) (training window, evaluation)",
            &["success_rate_pct", "eval_success_rate_pct"],
        )?,
    ];
    let right = vec![
        plot(rec, ids, "losses and diagnostics", &["losses/**"])?,
        plot(rec, ids, "env steps per second", &["env_steps_per_s"])?,
        view(
            rec,
            ids,
            "TimeSeries",
            "trust checks: window returns, |difference| vs beta",
            "/",
            &["/training/trust/**".to_string()],
        )?,
        view(
            rec,
            ids,
            "TextLog",
            "trust checks",
            "/",
            &["/training/trust_checks".to_string()],
        )?,
    ];
    let left = container(rec, ids, ContainerKind::Vertical, None, &left, None)?;
    let right = container(
        rec,
        ids,
        ContainerKind::Vertical,
        None,
        &right,
        Some(&[3.0, 1.0, 2.0, 1.0]),
    )?;
    container(
        rec,
        ids,
        ContainerKind::Horizontal,
        Some("training"),
        &[left, right],
        None,
    )
}

/// A trust check's tab: both cars in one 3D view (the Explorer orange, the Expert blue, the
/// camera on the Expert), their step rewards, speeds and events side by side.
fn twin_tab(
    rec: &RecordingStream,
    ids: &mut Ids,
    towns: &[String],
    twin: &TwinTab,
) -> RecordingStreamResult<Item> {
    let roots = [&twin.explorer.root, &twin.expert.root].map(|r| format!("/{r}"));
    let contents = scene_contents(towns, &roots);
    let scene = view(
        rec,
        ids,
        "3D",
        &format!("3D: {}", twin.title),
        "/",
        &contents,
    )?;
    follow(rec, &scene, &twin.expert)?;
    let both =
        |leaf: &str| -> Vec<String> { roots.iter().map(|r| format!("{r}/{leaf}")).collect() };
    let mut actions = both("action/steer");
    actions.extend(both("action/throttle_brake"));
    let side = vec![
        view(
            rec,
            ids,
            "TimeSeries",
            "reward per step (explorer, expert)",
            "/",
            &both("reward/total"),
        )?,
        view(
            rec,
            ids,
            "TimeSeries",
            "speed (km/h)",
            "/",
            &both("speed_kmh"),
        )?,
        view(rec, ids, "TimeSeries", "action", "/", &actions)?,
        view(
            rec,
            ids,
            "TextLog",
            "events (explorer, expert)",
            "/",
            &both("events"),
        )?,
    ];
    let side = container(rec, ids, ContainerKind::Vertical, None, &side, None)?;
    container(
        rec,
        ids,
        ContainerKind::Horizontal,
        Some(&twin.title),
        &[scene, side],
        Some(&[3.0, 2.0]),
    )
}

/// What a 3D view shows: the towns without their props, and the episodes under `roots`
/// without their raster images.
fn scene_contents(towns: &[String], roots: &[String]) -> Vec<String> {
    let mut q: Vec<String> = towns.iter().map(|t| format!("/{t}/**")).collect();
    q.extend(towns.iter().map(|t| format!("- /{t}/props")));
    for r in roots {
        q.push(format!("{r}/**"));
        q.push(format!("- {r}/raster"));
    }
    q
}

/// The first camera of `scene`: behind `ep`'s start and up, looking at its car, which it
/// then follows at about 21 m (`tracking_entity`: the car's invisible
/// [`crate::rerun_log::CAMERA_FRAME`], whose size sets the distance).
fn follow(rec: &RecordingStream, scene: &Item, ep: &EpisodeTab) -> RecordingStreamResult<()> {
    let [x, y, yaw] = ep.start;
    let (s, c) = yaw.sin_cos();
    let eye = [(x - 18.0 * c) as f32, (y - 18.0 * s) as f32, 11.0];
    rec.log(
        format!("{}/EyeControls3D", scene.path),
        &bp::EyeControls3D::new()
            .with_position(eye)
            .with_look_target([x as f32, y as f32, 0.0])
            .with_eye_up([0.0, 0.0, 1.0])
            .with_tracking_entity(
                format!("/{}/{}", ep.root, crate::rerun_log::CAMERA_FRAME).as_str(),
            ),
    )
}

/// One episode's tab (module docs).
fn episode_tab(
    rec: &RecordingStream,
    ids: &mut Ids,
    towns: &[String],
    ep: &EpisodeTab,
) -> RecordingStreamResult<Item> {
    let root = format!("/{}", ep.root);
    let contents = scene_contents(towns, std::slice::from_ref(&root));
    let scene = view(rec, ids, "3D", &format!("3D: {}", ep.title), "/", &contents)?;
    follow(rec, &scene, ep)?;
    let plot = |rec: &RecordingStream, ids: &mut Ids, name: &str, q: &[&str]| {
        let q: Vec<String> = q.iter().map(|e| format!("{root}/{e}")).collect();
        view(rec, ids, "TimeSeries", name, "/", &q)
    };
    let mut side = vec![
        plot(rec, ids, "reward terms", &["reward/**"])?,
        plot(rec, ids, "action", &["action/**"])?,
        plot(
            rec,
            ids,
            "speed (km/h) and route progress (%)",
            &["speed_kmh", "route_progress_pct"],
        )?,
        view(
            rec,
            ids,
            "TextLog",
            "events",
            "/",
            &[format!("{root}/events")],
        )?,
    ];
    let mut shares = vec![3.0, 2.0, 2.0, 2.0];
    if ep.raster {
        side.push(view(
            rec,
            ids,
            "2D",
            "raster",
            &format!("{root}/raster"),
            &["$origin".to_string()],
        )?);
        shares.push(2.0);
    }
    let side = container(
        rec,
        ids,
        ContainerKind::Vertical,
        None,
        &side,
        Some(&shares),
    )?;
    container(
        rec,
        ids,
        ContainerKind::Horizontal,
        Some(&ep.title),
        &[scene, side],
        Some(&[3.0, 2.0]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_distinct_uuids_that_differ_by_role() {
        let mut ids = Ids::default();
        let (a, b) = (uuid_text(&ids.next("x")), uuid_text(&ids.next("x")));
        assert_ne!(a, b);
        for u in [&a, &b] {
            assert_eq!(u.len(), 36, "{u}");
            assert_eq!(u.matches('-').count(), 4, "{u}");
            assert_eq!(&u[14..15], "4", "version 4: {u}");
        }
        // The first item of two layouts: the same id only for the same role.
        let first = |role: &str| uuid_text(&Ids::default().next(role));
        assert_eq!(first("view 3D a"), first("view 3D a"));
        assert_ne!(first("view 3D a"), first("view TimeSeries a"));
    }
}
