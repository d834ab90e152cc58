//! The `flexplant` command line.
fn main() {
    eprintln!("flexplant: no command yet");
    std::process::exit(2);
}
