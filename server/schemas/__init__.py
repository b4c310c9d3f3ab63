"""Request and response models of the HTTP API (``XCreate``, ``XUpdate``, ``XPublic``)."""
