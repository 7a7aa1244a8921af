"""The LIBERO environment layer: suites and tasks, protocol constants, env, scene view."""
