"""pcckit.codegen: CasADi functions of a robot model -> deterministic C sources."""
