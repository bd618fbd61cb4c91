"""``catheter-router``: a Zenoh router with the project's transport and access-control options."""
