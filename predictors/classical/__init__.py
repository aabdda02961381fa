"""Classical forecasters: last seen, constant velocity, constant turn (each from the
tracker's estimate) and DMD on delay coordinates. No torch."""
