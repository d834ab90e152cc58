//! The `flexplant` command line (see `flexplant --help`); the commands live in
//! `flexplant::cli`.
fn main() {
    std::process::exit(flexplant::cli::main(std::env::args().collect()));
}
