"""The experiment suites of the map-based system: Tables I, II and IV (plan, queue, report)."""
