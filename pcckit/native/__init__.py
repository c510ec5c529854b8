"""pcckit.native: the C backend: the content-addressed build cache of generated and runtime C
(`cbuild`) and the ctypes bindings to the built libraries (`clib`)."""
