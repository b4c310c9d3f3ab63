"""Storage: engine and sessions, ORM models, repositories and schema migrations."""
