"""sem_dashboard: the lab page — the live SEM image with what the loops see, every node's
status, the curves of a run and buttons for the jobs, in a browser on localhost."""
