fn main() {
    std::process::exit(bdpm::cli::main());
}
