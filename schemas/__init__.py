"""nutmon.schemas: the message contract (JSON Schema per message) and its codec."""
