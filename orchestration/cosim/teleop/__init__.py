"""The teleoperator application (Mahvash & Okamura 2007) on the engine: built-in FMUs, shipped
topologies, scenario metrics, identification, frequency-domain analysis and the paper's reproduction."""
