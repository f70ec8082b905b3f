//! `aerograsp resources --prefix P [--clean] [--json]`: what iceoryx2 holds for an ensemble.

use clap::Args;

#[derive(Args, Debug)]
pub struct ResourcesArgs {
    /// The ensemble prefix (the ensemble name unless `up --prefix` set another).
    #[arg(long, visible_alias = "ensemble")]
    pub prefix: String,
    /// Remove what dead nodes of this ensemble left behind.
    #[arg(long)]
    pub clean: bool,
    /// Print JSON: {"nodes":[{"name","alive"}],"services":[...]}
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: ResourcesArgs) -> i32 {
    if a.clean {
        match aerograsp_bus::cleanup_dead_nodes(&a.prefix) {
            Ok(n) => eprintln!("cleaned {n} dead node(s)"),
            Err(e) => {
                eprintln!("error: {e}");
                return 1;
            }
        }
    }
    let nodes = match aerograsp_bus::ensemble_nodes(&a.prefix) {
        Ok(n) => n,
        Err(e) => {
            eprintln!("error: {e}");
            return 1;
        }
    };
    let services = match aerograsp_bus::ensemble_services(&a.prefix) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return 1;
        }
    };
    if a.json {
        let v = serde_json::json!({
            "nodes": nodes.iter().map(|(n, alive)| serde_json::json!({"name": n, "alive": alive})).collect::<Vec<_>>(),
            "services": services,
        });
        println!("{v}");
    } else {
        println!(
            "{} node(s), {} service(s) for prefix {:?}",
            nodes.len(),
            services.len(),
            a.prefix
        );
        for (n, alive) in &nodes {
            println!("  node {n} ({})", if *alive { "alive" } else { "dead" });
        }
        for s in &services {
            println!("  service {s}");
        }
    }
    0
}
