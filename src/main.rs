//! The `pneuhyd` command-line tool; see `pneuhyd --help`.

fn main() {
    std::process::exit(pneuhyd::cli::main());
}
