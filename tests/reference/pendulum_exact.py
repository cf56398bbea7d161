from analyze.exact import exact_pendulum  # noqa: F401  (moved to analyze; the tests keep this import path)
