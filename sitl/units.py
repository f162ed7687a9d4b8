"""Conversions between JSBSim's English units and SI. Used only inside sitl/."""

FT_TO_M = 0.3048
M_TO_FT = 1.0 / FT_TO_M
LBF_TO_N = 4.4482216152605
N_TO_LBF = 1.0 / LBF_TO_N
SLUG_FT3_TO_KG_M3 = 515.378818
NM_TO_LBF_FT = N_TO_LBF * M_TO_FT
