//! Floating-base dynamics of the hex-rotor with its 7-DoF arm: joint velocity servos, gripper, and the base's
//! coupled motion (moving CoM and inertia, reaction of the arm's motion) for plant-sim.
//!
//! # Formulation
//!
//! Eight rigid bodies: the hex (mass m_h, CoM at O, inertia `hex_inertia` about O) and links 1..7, link i
//! moving with DH frame i. Link mass, CoM and inertia are those of [`crate::arm::mass_properties`]: a uniform
//! thin rod along o_{i−1}→o_i centred on its CoM (a point mass for zero-length links), so at rest the two
//! models agree exactly.
//!
//! The joints are kinematically driven ("prescribed joint motion"): q̈ comes from the servo model
//! ([`ArmServo`]) or is given directly; the 6 base accelerations (a_O, ω̇) are the only unknowns. They
//! follow from the floating-base Newton–Euler equations:
//!
//! 1. RNEA outward pass, all vectors in body coordinates at the current instant, with the base
//!    acceleration set to zero: ω_i = ω_{i−1} + z_{i−1} q̇_i,
//!    α_i = α_{i−1} + z_{i−1} q̈_i + ω_{i−1} × z_{i−1} q̇_i,
//!    a(p) = a(o_{i−1}) + α_i × (p − o_{i−1}) + ω_i × (ω_i × (p − o_{i−1})), starting from
//!    ω_0 = ω, α_0 = 0, a(o_0) = ω × (ω × ᴮp_A). This gives the bias accelerations of every link CoM.
//! 2. Bias wrench about O (this is the base row of the RNEA inward pass, summed directly because
//!    the internal joint forces cancel): f_b = Σ m_i a_i,
//!    n_b = ω × I_h ω + Σ (c_i × m_i a_i + I_i α_i + ω_i × I_i ω_i).
//! 3. Composite rigid-body inertia of the whole (locked) system about O,
//!    `M_c = [[m_s I, −m_s [r_oc]×], [m_s [r_oc]×, I_O]]`, solved in closed form through the inertia about
//!    the CoM: ω̇ = I_C⁻¹ (n' − r_oc × f'), a_O = f'/m_s − ω̇ × r_oc, with (f', n') = external wrench about
//!    O (rotor wrench, gravity m_i g at every CoM, optional world forces at the link CoMs) minus the bias.
//!
//! The state (p_O, v_O world; attitude body → world; ω body; q, q̇) is integrated with RK4, q̈ held over
//! the step, the quaternion renormalised after each step. Nothing in a step allocates.

mod base;
mod newton_euler;
mod servo;
#[cfg(test)]
mod tests;

pub use base::{BaseAccelerations, BaseState, BaseWrench, FloatingBase, SystemMomentum};
pub use servo::{ArmServo, Gripper, GripperCommand, JointDrive, MultibodyConfig};
