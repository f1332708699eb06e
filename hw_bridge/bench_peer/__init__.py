"""The loop benchmark's controller peer: a zero-torque lockstep controller in its own process
(``python -m hw_bridge.bench_peer.node``), started by :func:`hw_bridge.bench.bench_cross_process`."""
