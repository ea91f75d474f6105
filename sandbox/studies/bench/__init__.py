from .cases import CASES, DEFAULT_OUT, exact_bounces, run_cases  # noqa: F401
