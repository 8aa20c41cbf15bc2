//! [`Town`] -> OpenDRIVE 1.4 text ([`to_xodr`]).
//!
//! Every ocirl road becomes one road (`junction="-1"`) whose reference line is the road's
//! centre line, mouth to mouth: forward lanes are its right lanes (-1, -2, ...), backward
//! lanes its left lanes, a sidewalk lane outside each side when the road has sidewalks.
//! Every junction becomes a `<junction>`, and each of its lane connections a connecting road
//! of one right lane whose reference line is the connection's centerline (a lane offset of
//! half the lane width puts the lane's centre on it), linked to the incoming and outgoing
//! road lanes. Reference lines are written as `<line>` records, one per polyline segment
//! (collinear segments merged): ocirl keeps polylines, not the arcs they were sampled from
//! (bends are sampled every 2 degrees, so headings jump by at most that much between lines).

use std::fmt::Write;

use crate::geom::{dist, heading_of, sub, wrap_angle};
use crate::town::{LaneKind, Town};
use crate::{LaneId, Vec2};

/// The OpenDRIVE 1.4 text of a town.
pub fn to_xodr(town: &Town) -> String {
    let mut out = String::new();
    let (lo, hi) = town.bounds();
    let nr = town.roads().len();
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
    // OpenDRIVE lane id of a road lane: forward lane i is -(i+1), backward lane i is i+1.
    let odr_lane = |id: LaneId| -> (usize, i32, bool) {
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
    };
    for r in town.roads() {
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
        let links = format!(
            "            <predecessor elementType=\"junction\" elementId=\"{}\"/>\n            <successor elementType=\"junction\" elementId=\"{}\"/>\n",
            r.from.0, r.to.0
        );
        road_xml(
            &mut out,
            r.id.0 as usize,
            &r.name,
            -1,
            r.centerline.points(),
            0.0,
            &links,
            &lanes,
        );
    }
    // Connecting roads, numbered after the roads, junction by junction.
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
            let (rin, id_in, fwd_in) = odr_lane(lin);
            let (rout, id_out, fwd_out) = odr_lane(lout);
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
                &mut out,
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
    out.push_str(&junctions);
    out.push_str("</OpenDRIVE>\n");
    out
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
    let lines = merged_lines(pts);
    let length: f64 = lines.iter().map(|(_, _, l)| l).sum();
    let _ = writeln!(
        out,
        "    <road name=\"{}\" length=\"{length}\" id=\"{id}\" junction=\"{junction}\">\n        <link>\n{links}        </link>\n        <planView>",
        escape(name)
    );
    let mut s = 0.0;
    for (p, hdg, len) in &lines {
        let _ = writeln!(
            out,
            "            <geometry s=\"{s}\" x=\"{}\" y=\"{}\" hdg=\"{hdg}\" length=\"{len}\">\n                <line/>\n            </geometry>",
            p[0], p[1]
        );
        s += len;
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

/// A polyline as straight records (start, heading, length), collinear segments merged and
/// segments shorter than a millimetre dropped.
fn merged_lines(pts: &[Vec2]) -> Vec<(Vec2, f64, f64)> {
    let mut out: Vec<(Vec2, f64, f64)> = Vec::new();
    for w in pts.windows(2) {
        let len = dist(w[0], w[1]);
        if len < 1e-3 {
            continue;
        }
        let h = heading_of(sub(w[1], w[0]));
        if let Some(last) = out.last_mut()
            && wrap_angle(last.1 - h).abs() < 1e-9
        {
            last.2 = dist(last.0, w[1]);
            continue;
        }
        out.push((w[0], h, len));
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
