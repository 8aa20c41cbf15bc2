//! Prints what an OpenDRIVE import gives (a development aid): `cargo run -p ocirl-towns
//! --example odr_stats -- carla:Town01`.
fn main() {
    for spec in std::env::args().skip(1) {
        let t0 = std::time::Instant::now();
        match ocirl_towns::Town::from_spec(&spec) {
            Ok(t) => {
                let conn = t.lanes().iter().filter(|l| l.is_connection()).count();
                println!(
                    "{spec}: {:.3} km, {} junctions {:?}, {} roads, {} road lanes, {} connections, connected {}, {:.0} ms",
                    t.drivable_length() / 1000.0,
                    t.junctions().len(),
                    t.junctions()
                        .iter()
                        .map(|j| j.roads.len())
                        .collect::<Vec<_>>(),
                    t.roads().len(),
                    t.lanes().len() - conn,
                    conn,
                    t.is_strongly_connected(),
                    t0.elapsed().as_secs_f64() * 1e3
                );
            }
            Err(e) => println!("{spec}: {e}"),
        }
    }
}
