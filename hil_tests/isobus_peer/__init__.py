"""ISOBUS test peers on AgIsoStack++ (VT server, TC server, a VT+TC client) and their driver."""
