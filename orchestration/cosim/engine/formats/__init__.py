"""File formats in and out: SSP and OSP import, OSP/SSP/network-FMU export, JUnit reports."""
