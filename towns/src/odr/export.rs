//! [`Town`] -> OpenDRIVE 1.4 text ([`to_xodr`]).
//!
//! Every ocirl road becomes one road (`junction="-1"`) whose reference line is the road's
//! centre line, mouth to mouth: forward lanes are its right lanes (-1, -2, ...), backward
//! lanes its left lanes, a sidewalk lane outside each side when the road has sidewalks.
//! Every junction becomes a `<junction>`, and each of its lane connections a connecting road
//! of one right lane whose reference line is the connection's centerline (a lane offset of
//! half the lane width puts the lane's centre on it), linked to the incoming and outgoing
//! road lanes. Reference lines are rebuilt from the polylines ocirl keeps: runs of equal
//! chords turning by equal angles (how bends are sampled) become `<arc>` records through the
//! chords' ends, the rest `<line>` records (collinear segments merged); where a run meets a
//! line the heading may step by half a sampling angle (at most about 1.5 degrees).

use std::fmt::Write;

use crate::geom::{dist, heading_of, sub, wrap_angle};
use crate::town::{LaneKind, Town};
use crate::{LaneId, Vec2};

/// The OpenDRIVE 1.4 text of a town: the header, one road per ocirl road, then the
/// connecting roads and the junctions.
pub fn to_xodr(town: &Town) -> String {
    let mut out = String::new();
    let (lo, hi) = town.bounds();
    out.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<OpenDRIVE>\n");
    let _ = writeln!(
        out,
        "    <header revMajor=\"1\" revMinor=\"4\" name=\"{}\" version=\"1\" north=\"{}\" south=\"{}\" east=\"{}\" west=\"{}\" vendor=\"ocirl\"/>",
        escape(town.name()),
        hi[1],
        lo[1],
        hi[0],
        lo[0]
    );
    for r in town.roads() {
        write_road(&mut out, town, r);
    }
    let junctions = write_connections(&mut out, town);
    out.push_str(&junctions);
    out.push_str("</OpenDRIVE>\n");
    out
}

/// OpenDRIVE road, lane id and direction of a road lane: forward lane i is -(i+1) (a right
/// lane), backward lane i is i+1.
fn odr_lane(town: &Town, id: LaneId) -> (usize, i32, bool) {
    match town.lane(id).kind {
        LaneKind::Road {
            road,
            forward,
            index,
        } => {
            let k = index as i32 + 1;
            (road.0 as usize, if forward { -k } else { k }, forward)
        }
        LaneKind::Connection { .. } => (0, 0, true),
    }
}

/// One ocirl road as an OpenDRIVE road outside junctions: backward lanes left, forward lanes
/// right, a sidewalk outside each, linked to its junctions (or to itself on a circuit).
fn write_road(out: &mut String, town: &Town, r: &crate::Road) {
    let mut lanes = String::new();
    let sw = r.sidewalk_width;
    lanes.push_str("                <left>\n");
    let nb = r.backward_lanes.len();
    if sw > 0.0 {
        lane_xml(&mut lanes, nb as i32 + 1, "sidewalk", sw, None, None);
    }
    for (i, &l) in r.backward_lanes.iter().enumerate().rev() {
        lane_xml(
            &mut lanes,
            i as i32 + 1,
            "driving",
            town.lane(l).width,
            None,
            None,
        );
    }
    lanes.push_str("                </left>\n");
    lanes.push_str(CENTER);
    lanes.push_str("                <right>\n");
    for (i, &l) in r.forward_lanes.iter().enumerate() {
        lane_xml(
            &mut lanes,
            -(i as i32 + 1),
            "driving",
            town.lane(l).width,
            None,
            None,
        );
    }
    if sw > 0.0 {
        let k = r.forward_lanes.len() as i32 + 1;
        lane_xml(&mut lanes, -k, "sidewalk", sw, None, None);
    }
    lanes.push_str("                </right>\n");
    let link = |j: Option<crate::JunctionId>, contact: &str| match j {
        Some(j) => format!("elementType=\"junction\" elementId=\"{}\"", j.0),
        // A race track's circuit continues into itself.
        None => format!(
            "elementType=\"road\" elementId=\"{}\" contactPoint=\"{contact}\"",
            r.id.0
        ),
    };
    let links = format!(
        "            <predecessor {}/>\n            <successor {}/>\n",
        link(r.from, "end"),
        link(r.to, "start")
    );
    road_xml(
        out,
        r.id.0 as usize,
        &r.name,
        -1,
        r.centerline.points(),
        0.0,
        &links,
        &lanes,
    );
}

/// The connecting road of every junction connection, numbered after the roads, junction by
/// junction (written to `out`); returns the `<junction>` records that name them.
fn write_connections(out: &mut String, town: &Town) -> String {
    let nr = town.roads().len();
    let mut junctions = String::new();
    let mut next = nr;
    for j in town.junctions() {
        let _ = writeln!(
            junctions,
            "    <junction id=\"{}\" name=\"{}\">",
            j.id.0,
            escape(&j.name)
        );
        for (k, &c) in j.connections.iter().enumerate() {
            let lane = town.lane(c);
            let (Some(&lin), Some(&lout)) = (lane.predecessors.first(), lane.successors.first())
            else {
                continue;
            };
            let (rin, id_in, fwd_in) = odr_lane(town, lin);
            let (rout, id_out, fwd_out) = odr_lane(town, lout);
            // A forward lane arrives at its road's end and leaves from its start.
            let links = format!(
                "            <predecessor elementType=\"road\" elementId=\"{rin}\" contactPoint=\"{}\"/>\n            <successor elementType=\"road\" elementId=\"{rout}\" contactPoint=\"{}\"/>\n",
                if fwd_in { "end" } else { "start" },
                if fwd_out { "start" } else { "end" }
            );
            let mut lanes = String::new();
            lanes.push_str(CENTER);
            lanes.push_str("                <right>\n");
            lane_xml(
                &mut lanes,
                -1,
                "driving",
                lane.width,
                Some(id_in),
                Some(id_out),
            );
            lanes.push_str("                </right>\n");
            road_xml(
                out,
                next,
                &format!("{} connection {k}", j.name),
                j.id.0 as i64,
                lane.centerline.points(),
                lane.width / 2.0,
                &links,
                &lanes,
            );
            let _ = writeln!(
                junctions,
                "        <connection id=\"{k}\" incomingRoad=\"{rin}\" connectingRoad=\"{next}\" contactPoint=\"start\">\n            <laneLink from=\"{id_in}\" to=\"-1\"/>\n        </connection>"
            );
            next += 1;
        }
        junctions.push_str("    </junction>\n");
    }
    junctions
}

const CENTER: &str = "                <center>\n                    <lane id=\"0\" type=\"none\" level=\"false\"/>\n                </center>\n";

/// One `<road>`: plan view of `<line>`s along `pts`, a constant lane offset, the lanes.
#[allow(clippy::too_many_arguments)]
fn road_xml(
    out: &mut String,
    id: usize,
    name: &str,
    junction: i64,
    pts: &[Vec2],
    offset: f64,
    links: &str,
    lanes: &str,
) {
    let records = plan_view(pts);
    let length: f64 = records.iter().map(|r| r.length).sum();
    let _ = writeln!(
        out,
        "    <road name=\"{}\" length=\"{length}\" id=\"{id}\" junction=\"{junction}\">\n        <link>\n{links}        </link>\n        <planView>",
        escape(name)
    );
    let mut s = 0.0;
    for r in &records {
        let shape = match r.curvature {
            Some(k) => format!("<arc curvature=\"{k}\"/>"),
            None => "<line/>".to_string(),
        };
        let _ = writeln!(
            out,
            "            <geometry s=\"{s}\" x=\"{}\" y=\"{}\" hdg=\"{}\" length=\"{}\">\n                {shape}\n            </geometry>",
            r.start[0], r.start[1], r.hdg, r.length
        );
        s += r.length;
    }
    let _ = writeln!(
        out,
        "        </planView>\n        <lanes>\n            <laneOffset s=\"0\" a=\"{offset}\" b=\"0\" c=\"0\" d=\"0\"/>\n            <laneSection s=\"0\">\n{lanes}            </laneSection>\n        </lanes>\n    </road>"
    );
}

/// One `<lane>` of constant width, with optional predecessor and successor lane links.
fn lane_xml(
    out: &mut String,
    id: i32,
    kind: &str,
    width: f64,
    pred: Option<i32>,
    succ: Option<i32>,
) {
    let _ = writeln!(
        out,
        "                    <lane id=\"{id}\" type=\"{kind}\" level=\"false\">"
    );
    if pred.is_some() || succ.is_some() {
        out.push_str("                        <link>\n");
        if let Some(p) = pred {
            let _ = writeln!(out, "                            <predecessor id=\"{p}\"/>");
        }
        if let Some(s) = succ {
            let _ = writeln!(out, "                            <successor id=\"{s}\"/>");
        }
        out.push_str("                        </link>\n");
    }
    let _ = writeln!(
        out,
        "                        <width sOffset=\"0\" a=\"{width}\" b=\"0\" c=\"0\" d=\"0\"/>\n                    </lane>"
    );
}

/// One plan view record: a line, or an arc of `curvature`.
struct Record {
    start: Vec2,
    hdg: f64,
    length: f64,
    curvature: Option<f64>,
}

/// A polyline as plan view records. Runs of at least two equal chords turning by the same
/// angle at every inner vertex (how ocirl samples a circular bend) become one arc through
/// the chords' ends; the other segments become lines, collinear ones merged; segments
/// shorter than a millimetre are dropped.
fn plan_view(pts: &[Vec2]) -> Vec<Record> {
    let mut segs: Vec<(Vec2, Vec2)> = Vec::new();
    for w in pts.windows(2) {
        if dist(w[0], w[1]) >= 1e-3 {
            segs.push((w[0], w[1]));
        }
    }
    let n = segs.len();
    let heading = |i: usize| heading_of(sub(segs[i].1, segs[i].0));
    let length = |i: usize| dist(segs[i].0, segs[i].1);
    // Turn between segment i - 1 and segment i.
    let turn = |i: usize| wrap_angle(heading(i) - heading(i - 1));
    let same = |a: f64, b: f64| (a - b).abs() <= 1e-6 + 1e-4 * a.abs().max(b.abs());
    let mut out: Vec<Record> = Vec::new();
    let mut i = 0;
    while i < n {
        // The longest run of chords from i with equal lengths and equal, non-zero turns.
        let mut j = i + 1;
        if i + 1 < n {
            let t = turn(i + 1);
            if t.abs() > 1e-7 && t.abs() < 0.5 && same(length(i), length(i + 1)) {
                j = i + 2;
                while j < n && same(turn(j), t) && same(length(j), length(i)) {
                    j += 1;
                }
            }
        }
        if j - i >= 2 {
            let t = turn(i + 1);
            let chord = length(i);
            let k = 2.0 * (t / 2.0).sin() / chord;
            out.push(Record {
                start: segs[i].0,
                hdg: heading(i) - t / 2.0,
                length: (j - i) as f64 * t / k,
                curvature: Some(k),
            });
            i = j;
            continue;
        }
        let h = heading(i);
        match out.last_mut() {
            Some(last) if last.curvature.is_none() && wrap_angle(last.hdg - h).abs() < 1e-9 => {
                last.length = dist(last.start, segs[i].1);
            }
            _ => out.push(Record {
                start: segs[i].0,
                hdg: h,
                length: length(i),
                curvature: None,
            }),
        }
        i += 1;
    }
    out
}

/// XML attribute escaping.
fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            _ => o.push(c),
        }
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampled_bends_become_arcs() {
        // A 10 m line, a 90-degree bend of radius 20 sampled every 2 degrees, a 10 m line.
        let mut pts = vec![[-10.0, 0.0], [0.0, 0.0]];
        for i in 1..=45 {
            let a = (2.0 * i as f64).to_radians();
            pts.push([20.0 * a.sin(), 20.0 - 20.0 * a.cos()]);
        }
        pts.push([20.0, 30.0]);
        let r = plan_view(&pts);
        assert_eq!(
            r.len(),
            3,
            "{:?}",
            r.iter().map(|x| x.curvature).collect::<Vec<_>>()
        );
        assert!(r[0].curvature.is_none() && r[2].curvature.is_none());
        let k = r[1].curvature.unwrap();
        assert!((k - 0.05).abs() < 1e-9, "{k}");
        assert!(r[1].hdg.abs() < 1e-9);
        assert!((r[1].length - 10.0 * std::f64::consts::PI).abs() < 1e-9);
        assert!((r[2].hdg - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    }

    #[test]
    fn exported_towns_use_arcs() {
        let text = to_xodr(&Town::preset("town1").unwrap());
        assert!(text.matches("<arc ").count() > 50);
        assert!(text.starts_with("<?xml"));
    }
}
