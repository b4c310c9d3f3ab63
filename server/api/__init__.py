"""The HTTP edge: dependencies, error mapping and one router per resource."""
