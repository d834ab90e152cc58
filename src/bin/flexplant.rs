//! The `flexplant` command line (see `flexplant --help`); the commands live in
//! `flexplant::cli` (`simulate` in every fidelity), `flexplant::cli::perturbation`
//! (`modes`) and `flexplant::cli::chart` (`chart`).
fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(code) = flexplant::cli::chart::main(&args[1..]) {
        std::process::exit(code);
    }
    if let Some(code) = flexplant::cli::perturbation::main(&args[1..]) {
        std::process::exit(code);
    }
    std::process::exit(flexplant::cli::main(args));
}
