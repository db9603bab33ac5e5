"""Ray driver for cassette: the job's plan (`cassette collect --plan N`) run as one Ray task per unit."""
