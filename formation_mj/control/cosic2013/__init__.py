"""The paper's controllers (Ćosić et al. 2013): TTC, OAC/VAC, CC, one compiled step."""
