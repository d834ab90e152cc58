//! fmu-build: packages a scene into an FMU (to be written).
fn main() {
    eprintln!("fmu-build: not yet written");
    std::process::exit(2);
}
