"""pcckit.calibration: identifying a model file's parameters from static samples: the PCC NLP
(`pcc`), the rod-model calibration (`rod`), and data files, reports and calibrated model files
(`calibrate`)."""
