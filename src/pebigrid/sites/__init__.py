"""Sites for constraints: face constraints (faults, fractures), cell constraints (wells),
and conflict removal for background sites."""
