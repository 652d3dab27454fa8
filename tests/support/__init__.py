"""Code the test modules share: numpy references written apart from the core, the synthetic
world of the binding tests, and the short simulated-and-reconstituted arcs."""
