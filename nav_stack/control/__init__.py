"""Path-following controllers: an estimate in, a twist out."""
