"""Closed-loop runs: a preview controller driving a plant over a scenario."""
