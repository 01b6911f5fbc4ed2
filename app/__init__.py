"""The application: a Shot (one scene simulated and drawn), the interactive window with
its scene switching, and the Taichi backend selection the command line and the benchmarks
share."""
