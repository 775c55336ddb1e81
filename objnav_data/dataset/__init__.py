"""RoboTHOR-format episode datasets: the task's constants, loading and validation, difficulty
splits, fetching the challenge data, and the path-length figure."""
