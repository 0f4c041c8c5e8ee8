//! The histories of chosen balls (`run.track_balls`): position, velocity and spin at the
//! start of the run and at every time-series row, written as `balls.csv`.

use crate::engine::World;
use glam::DVec3;

/// One recorded state of one ball.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BallSample {
    /// Simulated time of the run [s].
    pub t_s: f64,
    /// Index of the ball (as stored).
    pub ball: usize,
    /// Centre [m].
    pub pos: DVec3,
    /// Velocity [m/s].
    pub vel: DVec3,
    /// Spin [rad/s].
    pub omega: DVec3,
}

/// The samples of the tracked balls, in time order, balls in the order listed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BallTrack {
    balls: Vec<usize>,
    /// Every sample so far.
    pub samples: Vec<BallSample>,
}

impl BallTrack {
    /// A track of `balls` (indices checked by the scenario's validation).
    pub fn new(balls: Vec<usize>) -> Self {
        BallTrack {
            balls,
            samples: Vec::new(),
        }
    }

    /// Whether any ball is tracked.
    pub fn is_empty(&self) -> bool {
        self.balls.is_empty()
    }

    /// Record the tracked balls' state now.
    pub fn record(&mut self, world: &World) {
        let b = &world.balls;
        for &i in &self.balls {
            if i < b.len() {
                self.samples.push(BallSample {
                    t_s: world.time,
                    ball: i,
                    pos: b.pos[i],
                    vel: b.vel[i],
                    omega: b.omega[i],
                });
            }
        }
    }

    /// The samples of one ball, in time order.
    pub fn of(&self, ball: usize) -> impl Iterator<Item = &BallSample> {
        self.samples.iter().filter(move |s| s.ball == ball)
    }

    /// The CSV text: one line per ball and time, every number in the shortest form that
    /// reads back to the same f64.
    pub fn to_csv(&self) -> String {
        let mut s =
            String::from("t_s,ball,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s,wx_rad_s,wy_rad_s,wz_rad_s\n");
        for p in &self.samples {
            s.push_str(&format!("{:e},{}", p.t_s, p.ball));
            for v in [p.pos, p.vel, p.omega] {
                s.push_str(&format!(",{:e},{:e},{:e}", v.x, v.y, v.z));
            }
            s.push('\n');
        }
        s
    }
}
