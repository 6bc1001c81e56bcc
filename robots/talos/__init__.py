"""Talos (talos_reduced of example-robot-data): sanitised model, frames, contacts, posture, QP configuration."""

from ocp_preview.robots.talos.model import load_talos

load = load_talos

__all__ = ["load", "load_talos"]
