"""Package data (installed as hil.data): CRAFT's config and DBC, the two-process and vcan variants, scenarios."""
