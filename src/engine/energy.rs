//! The energy ledger: work put in by tools and gravity against the energy stored and
//! dissipated, for checking a run's balance.

/// Running totals [J].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EnergyLedger {
    /// Work done on the balls by the tools.
    pub work_tools: f64,
    /// Work done on the balls by gravity.
    pub work_gravity: f64,
    /// Dissipated by friction slip (sliding and rolling).
    pub slip: f64,
    /// Dissipated by contact dashpots.
    pub dashpot: f64,
    /// Dissipated by local damping.
    pub local_damping: f64,
}

/// The energy a world holds at one instant [J].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EnergyState {
    /// Kinetic, translational plus rotational.
    pub kinetic: f64,
    /// Elastic energy in contact springs (normal, shear, rolling).
    pub contact_strain: f64,
    /// Elastic energy in intact bonds.
    pub bond_strain: f64,
}

impl EnergyState {
    /// Kinetic plus strain.
    pub fn total(&self) -> f64 {
        self.kinetic + self.contact_strain + self.bond_strain
    }
}
