"""The study: its registry of domains and models, the store of what it builds, the training schedule,
the context experiments read, the run loop and the reports (`velnet run`, `velnet report`)."""
