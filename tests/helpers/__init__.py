"""Helper programs and data shared by the tests."""
