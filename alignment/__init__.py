"""cadloc.alignment — see the issues for what lands here."""
