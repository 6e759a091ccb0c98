"""Stages that are not a method's: one module each, `run(job, events)`."""
