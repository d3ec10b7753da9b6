//! Aligning chunks into one world frame: confidence-weighted Sim(3) (Umeyama) and the authors SE(3) mode.
