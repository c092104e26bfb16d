"""What the commands run end to end: the demo, evaluation, the DSEC submission and their reports."""
