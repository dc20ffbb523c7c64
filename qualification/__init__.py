"""Gold pairs, qualification tests and attempts, honeypots during work."""
