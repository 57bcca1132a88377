"""Speed and accuracy benchmarks of dob-env (run by ``make bench``, never as timed tests)."""
