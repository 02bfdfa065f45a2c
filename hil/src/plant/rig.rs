//! What holds the gear up before it lands: nothing, the lab's pulley (section 6.1) or the thesis'
//! descent-rate thrust model (eq. 3.55).

use nalgebra::Vector3;

/// The lab's pulley rig: a rope from a fixed point above to the top of the body, paid out at a
/// constant rate. The rope is a stiff spring-damper that only pulls, so it goes slack once the gear
/// carries the weight, and the body swings freely below the fixed point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pulley {
    /// Height of the fixed point (pulley wheel) in the world (m); it sits straight above the
    /// initial attachment point.
    pub anchor_height: f64,
    /// Rate of change of the suspended height (m/s): negative lowers (the rope is paid out at
    /// -rate).
    pub rate: f64,
    /// Attachment point on the body (body frame, m).
    pub attachment: Vector3<f64>,
    /// Rope stiffness (N/m).
    pub stiffness: f64,
    /// Rope damping on the stretch rate (N s/m), ramped in over the first 2 mm of stretch.
    pub damping: f64,
}

impl Pulley {
    /// A pulley lowering at `rate` (m/s) from a fixed point at `anchor_height`, attached at the
    /// centre of the top face of a body of height `body_height`; rope 5 kN/m, 100 N s/m.
    pub fn new(anchor_height: f64, rate: f64, body_height: f64) -> Pulley {
        Pulley {
            anchor_height,
            rate,
            attachment: Vector3::new(0.0, 0.0, 0.5 * body_height),
            stiffness: 5000.0,
            damping: 100.0,
        }
    }
}

/// The thesis' thrust model, eq. 3.55: f_th = R [0, 0, C (zdot_d - zdot_cm) + m g], along the body
/// z axis, applied at the system CoM; the lift is bounded to `0..=max_lift_ratio * m g` (so a
/// tipped or falling body cannot be driven by an ever-growing regulator) and faded out linearly
/// after the first ground contact (the pilot reducing the lift, section 5.4.1, Fig. 5-5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thrust {
    /// Descent-rate gain C (N s/m).
    pub gain: f64,
    /// Desired vertical CoM velocity (m/s, negative descends).
    pub descent_rate: f64,
    /// Time over which the lift fades to zero after the first ground contact (s).
    pub release_time: f64,
    /// Upper bound of the lift, multiple of the total weight.
    pub max_lift_ratio: f64,
    /// The helicopter's own attitude hold, if any.
    pub hold: Option<AttitudeHold>,
}

impl Thrust {
    /// Lift along body z (eq. 3.55) at time `time` for CoM vertical velocity `zdot` and weight
    /// `weight` (N): faded linearly over `release_time` from the first ground contact at
    /// `touchdown` (none yet: full), bounded to `0..=max_lift_ratio * weight`. Both plants use it.
    pub fn magnitude(&self, touchdown: Option<f64>, time: f64, zdot: f64, weight: f64) -> f64 {
        let scale = match touchdown {
            None => 1.0,
            Some(t0) if self.release_time > 0.0 => (1.0 - (time - t0) / self.release_time).max(0.0),
            Some(_) => 0.0,
        };
        let lift = self.gain * (self.descent_rate - zdot) + weight;
        (scale * lift).clamp(0.0, self.max_lift_ratio * weight)
    }
}

/// The helicopter holding its attitude level with the cyclic (thesis chapter 8 names a more
/// realistic helicopter model as future work): a PD moment on roll and pitch, each bounded by
/// what tilting the lift by `max_cyclic_rad` about a rotor head `hub_height` above the CoM can
/// give, so the authority fades with the lift.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeHold {
    /// N m/rad.
    pub kp: f64,
    /// N m s/rad.
    pub kd: f64,
    /// Lever of the lift above the CoM (m).
    pub hub_height: f64,
    /// Largest cyclic tilt of the lift (rad).
    pub max_cyclic_rad: f64,
}

impl AttitudeHold {
    /// Body-frame moment for roll and pitch (rad), body rates `w` (rad/s) and lift `lift` (N).
    pub fn moment(&self, roll: f64, pitch: f64, w: &Vector3<f64>, lift: f64) -> Vector3<f64> {
        let limit = lift.max(0.0) * self.hub_height * self.max_cyclic_rad.sin();
        let axis = |angle: f64, rate: f64| (-self.kp * angle - self.kd * rate).clamp(-limit, limit);
        Vector3::new(axis(roll, w.x), axis(pitch, w.y), 0.0)
    }
}

/// The rig acting on the body.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Rig {
    /// Nothing: the gear falls freely.
    #[default]
    Free,
    /// The lab pulley.
    Pulley(Pulley),
    /// The thesis thrust model.
    Thrust(Thrust),
}

impl Rig {
    /// Check the rig's numbers.
    pub(crate) fn validate(&self) -> Result<(), String> {
        match self {
            Rig::Free => Ok(()),
            Rig::Pulley(p) => {
                let finite = [p.anchor_height, p.rate, p.stiffness, p.damping]
                    .iter()
                    .chain(p.attachment.iter())
                    .all(|v| v.is_finite());
                if !finite || p.stiffness <= 0.0 || p.damping < 0.0 {
                    Err("pulley: values must be finite, stiffness > 0, damping >= 0".to_string())
                } else {
                    Ok(())
                }
            }
            Rig::Thrust(t) => {
                let hold = t
                    .hold
                    .map_or([0.0; 4], |h| [h.kp, h.kd, h.hub_height, h.max_cyclic_rad]);
                let finite = [t.gain, t.descent_rate, t.release_time, t.max_lift_ratio]
                    .iter()
                    .chain(hold.iter())
                    .all(|v| v.is_finite());
                if !finite
                    || t.gain < 0.0
                    || t.release_time < 0.0
                    || t.max_lift_ratio < 0.0
                    || hold.iter().any(|v| *v < 0.0)
                {
                    Err("thrust: values must be finite and >= 0 (descent_rate: finite)".to_string())
                } else {
                    Ok(())
                }
            }
        }
    }
}
