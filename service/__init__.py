"""cadloc.service: the command line today, the HTTP service on top of the domain packages."""
