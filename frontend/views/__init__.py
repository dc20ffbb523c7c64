"""Page views, one module per page or group of pages; each checks permission, calls a service or presenter, renders."""
