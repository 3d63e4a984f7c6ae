use slabtrack::RunParams;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let p = if args.len() > 1 {
        RunParams::from_json_str(&args[1], "arg").unwrap()
    } else {
        RunParams::default()
    };
    let t = std::time::Instant::now();
    let prep = slabtrack::solve::prepare(&p).unwrap();
    println!(
        "prepare {:?} dof {} omega_max {} dt_max {} P {:?} iters {}",
        t.elapsed(),
        prep.track.dof(),
        prep.stability.omega_max,
        prep.stability.dt_max_s,
        prep.static_state.contact_forces,
        prep.static_state.iterations
    );
    let t = std::time::Instant::now();
    let out = prep.run().unwrap();
    println!("run {:?} steps {}", t.elapsed(), prep.n_steps);
    for (k, v) in &out.metrics {
        if k.ends_with("peak") || k.ends_with("std") || k.contains("factor") || k.contains("loss") {
            println!("{k:40} {v:.6e}");
        }
    }
}
