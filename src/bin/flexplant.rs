//! The `flexplant` command line (see `flexplant --help`); the commands live in
//! `flexplant::cli` (`simulate` in every fidelity), `flexplant::perturbation::cli`
//! (`modes`) and `flexplant::perturbation::chart` (`chart`).
fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(code) = flexplant::perturbation::chart::main(&args[1..]) {
        std::process::exit(code);
    }
    if let Some(code) = flexplant::perturbation::cli::main(&args[1..]) {
        std::process::exit(code);
    }
    std::process::exit(flexplant::cli::main(args));
}
