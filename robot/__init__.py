"""cadloc.robot — see the issues for what lands here."""
