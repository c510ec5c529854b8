"""pcckit.runtime: solvers, command line and bindings."""
