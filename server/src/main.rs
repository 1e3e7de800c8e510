//! `cogtraj-server`: see `cogtraj-server --help`.

fn main() -> anyhow::Result<()> {
    cogtraj_server::cli::main()
}
