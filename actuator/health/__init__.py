"""Health of one actuator from its history of estimates: thresholds, CUSUM, assessment, prognosis."""
