//! `footfall-sim`: the simulator's command line (being written).

fn main() {
    eprintln!("footfall-sim: the command line is being written (issue 3)");
    std::process::exit(2);
}
