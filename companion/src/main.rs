//! `companion`: fly a subsweep plan on an ArduSub vehicle (`run`), or plan a workspace and fly it, against our
//! embedded emulator when no vehicle is given (`mission`). The arguments, subcommands and exit codes are
//! `companion::cli`'s.

fn main() {
    std::process::exit(companion::cli::main());
}
