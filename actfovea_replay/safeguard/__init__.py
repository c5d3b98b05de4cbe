"""The safeguard around a frozen policy: the recovery bank, the action verifier and the
risk-adaptive executor (paper Secs. "Consistency-Guided Recovery and Action Verification" and
"Risk-Adaptive Execution and Safe Failure"), as a pure core."""
