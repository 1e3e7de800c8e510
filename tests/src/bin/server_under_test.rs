//! The real `cogtraj-server` command line, built inside this package so the tests can start it
//! as a separate process (cargo only hands a test the binaries of its own package).

fn main() -> anyhow::Result<()> {
    cogtraj_server::cli::main()
}
