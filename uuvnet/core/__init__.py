"""The vocabulary every layer shares: the scenario schema (config), the run's events and
observer hooks (observe), and the version. Imports nothing else of uuvnet."""
