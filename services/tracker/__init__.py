"""Tracker service: pose sources (simulated walkers and demonstrators, replay, cameras) for the bus."""
