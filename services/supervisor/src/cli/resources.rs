//! `aerograsp resources --prefix P [--clean] [--json]`: what iceoryx2 holds for an ensemble.

use clap::Args;

#[derive(Args, Debug)]
pub struct ResourcesArgs {
    /// The ensemble prefix (the ensemble name unless `up --prefix` set another).
    #[arg(long, visible_alias = "ensemble")]
    pub prefix: String,
    /// Remove what dead nodes of this ensemble left behind; with no node alive, also the
    /// ensemble's iceoryx2 root directory and its files in /dev/shm.
    #[arg(long)]
    pub clean: bool,
    /// Print JSON: {"nodes":[{"name","alive"}],"services":[...],"root":PATH|null,"shm":[...]}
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
        match aerograsp_bus::root::remove_ensemble_files(&a.prefix) {
            Ok(Some(r)) if r.root || r.shm_files > 0 => eprintln!(
                "removed the ensemble's iceoryx2 root{} and {} file(s) in /dev/shm",
                if r.root { "" } else { " (none)" },
                r.shm_files
            ),
            Ok(_) => {}
            Err(e) => {
                eprintln!("error: {e}");
                return 1;
            }
        }
    }
    let root = aerograsp_bus::root::ensemble_root(&a.prefix);
    let root = root.is_dir().then_some(root);
    let shm = aerograsp_bus::root::ensemble_shm_files(&a.prefix);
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
            "root": root.as_ref().map(|r| r.display().to_string()),
            "shm": shm,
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
        match &root {
            Some(r) => println!(
                "  iceoryx2 root {} and {} file(s) in /dev/shm",
                r.display(),
                shm.len()
            ),
            None if !shm.is_empty() => println!("  {} file(s) in /dev/shm", shm.len()),
            None => {}
        }
    }
    0
}
