"""One module per method, each with `run(job, events) -> summary`."""
