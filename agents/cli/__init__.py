"""``puma-impedance`` sub-commands of the residual-RL package (light imports: SB3, torch and Ray load on use)."""
