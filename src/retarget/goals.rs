//! The IK goals of each frame ([`IkGoals`]): where each foot should be while the performer's foot is in contact
//! (planted, with its pivot), and where each hand should reach (the performer's shoulder-to-hand vector scaled by
//! the arm-length ratio).

use super::*;

impl Retargeter {
    pub(super) fn compute_goals(&mut self, input: &RetargetInput<'_>, out: &CharacterPose) {
        crate::retarget::motion::frame_fk(
            &self.source,
            &self.src_world,
            input.root,
            &mut self.src_fk,
        );
        self.character.forward(
            &out.local,
            Some((out.translated_joint, out.translation)),
            &mut self.fk,
        );
        let m = &self.map.bones;
        let cpos = |fk: &[Mat4], j: usize| fk[j].w_axis.truncate();
        let mut goals = IkGoals {
            dt: input.dt,
            ..IkGoals::default()
        };
        for (k, (u, l, e, t)) in [
            (idx::L_UPPER_LEG, idx::L_LOWER_LEG, idx::L_FOOT, idx::L_TOES),
            (idx::R_UPPER_LEG, idx::R_LOWER_LEG, idx::R_FOOT, idx::R_TOES),
        ]
        .into_iter()
        .enumerate()
        {
            let (Some(uj), Some(lj), Some(ej)) = (m[u], m[l], m[e]) else {
                continue;
            };
            let src = &self.src_fk;
            let heel_at = src[e].position + src[e].rotation * self.heel_point;
            let ball_at = src[t].position + src[t].rotation * self.ball_point;
            let st = &mut self.feet[k];
            let (heel, ball) = match input.feet {
                Some(bits) => (bits & (1 << (2 * k)) != 0, bits & (2 << (2 * k)) != 0),
                None => {
                    // As the suit's switches close: a point below 3 cm slower than 0.5 m/s; open above 5 cm
                    // or faster than 0.9 m/s.
                    let switch = |on: bool, p: Vec3, prev: Option<Vec3>| {
                        let speed = prev
                            .filter(|_| input.dt > 0.0)
                            .map(|q| Vec3::new(p.x - q.x, 0.0, p.z - q.z).length() / input.dt)
                            .unwrap_or(0.0);
                        if on {
                            p.y < 0.05 && speed < 0.9
                        } else {
                            p.y < 0.03 && speed < 0.5
                        }
                    };
                    (
                        switch(st.heel, heel_at, st.prev_heel),
                        switch(st.ball, ball_at, st.prev_ball),
                    )
                }
            };
            st.heel = heel;
            st.ball = ball;
            let alpha = if self.plant.smoothing_s > 0.0 {
                (input.dt / self.plant.smoothing_s).clamp(0.0, 1.0)
            } else {
                1.0
            };
            for (i, (p, prev)) in [(heel_at, st.prev_heel), (ball_at, st.prev_ball)]
                .into_iter()
                .enumerate()
            {
                let v = match prev {
                    Some(q) if input.dt > 0.0 => {
                        Vec3::new(p.x - q.x, 0.0, p.z - q.z).length() / input.dt
                    }
                    _ => 0.0,
                };
                st.speed[i] += (v - st.speed[i]) * alpha;
            }
            st.prev_heel = Some(heel_at);
            st.prev_ball = Some(ball_at);
            let current = cpos(&self.fk, ej);
            let contact = heel || ball;
            let points = self.foot_points[k];
            // Both down: the lower of the performer's two points carries the foot (the heel from heel strike
            // through the flat foot, the ball once the heel rises), switching with 5 mm of hysteresis.
            let pivot = match (points, heel, ball) {
                (None, ..) | (_, false, false) => None,
                (_, true, false) => Some(Pivot::Heel),
                (_, false, true) => Some(Pivot::Ball),
                (_, true, true) => {
                    let rise = heel_at.y - ball_at.y;
                    Some(match st.planted {
                        Some((Pivot::Ball, _)) if rise > -0.005 => Pivot::Ball,
                        Some((Pivot::Heel, _)) if rise < 0.005 => Pivot::Heel,
                        _ if rise > 0.0 => Pivot::Ball,
                        _ => Pivot::Heel,
                    })
                }
            };
            // Speed planting: a carrying point the performer moves does not plant, or releases.
            let limit = if st.planted.is_some() {
                self.plant.release_speed
            } else {
                self.plant.plant_speed
            };
            let pivot = pivot.filter(|&p| st.speed[p as usize] < limit);
            let (target, anchor) = match (pivot, points) {
                (Some(pivot), Some(points)) => {
                    st.release = None;
                    let point = *points.get(pivot);
                    let here = point.at(&self.fk[point.joint]);
                    // A new plant keeps the point where it is: where the last output pose put it (the foot
                    // touches down slowly, rolls from heel to ball, or comes out of a release blend).
                    let planted = match st.planted {
                        Some((p, at)) if p == pivot => at,
                        _ => {
                            let at = st.last[pivot as usize].unwrap_or(here);
                            st.planted = Some((pivot, at));
                            at
                        }
                    };
                    let position = Vec3::new(planted.x, point.standing_y, planted.z);
                    (
                        // The ankle where the planted point needs it, the foot turned as transferred.
                        position - (here - current),
                        Some(Anchor {
                            pivot,
                            point,
                            position,
                        }),
                    )
                }
                _ => {
                    if st.planted.take().is_some() {
                        st.release = st.last_ankle.map(|a| (a - current, 0.0));
                    }
                    // Just released: ease from where the plant left the ankle onto the transfer.
                    let target = match st.release.as_mut() {
                        Some((offset, t)) if *t < self.plant.blend_s => {
                            *t += input.dt;
                            let w = (*t / self.plant.blend_s).clamp(0.0, 1.0);
                            let ease = 1.0 - w * w * (3.0 - 2.0 * w);
                            current + *offset * ease
                        }
                        _ => {
                            st.release = None;
                            current
                        }
                    };
                    (target, None)
                }
            };
            goals.feet[k] = Some(LimbGoal {
                joints: [uj, lj, ej],
                target,
                current,
                upper: cpos(&self.fk, uj),
                pole: cpos(&self.fk, lj),
                contact,
                anchor,
            });
        }
        for (k, (u, l, h)) in [
            (idx::L_UPPER_ARM, idx::L_LOWER_ARM, idx::L_HAND),
            (idx::R_UPPER_ARM, idx::R_LOWER_ARM, idx::R_HAND),
        ]
        .into_iter()
        .enumerate()
        {
            let (Some(uj), Some(lj), Some(hj)) = (m[u], m[l], m[h]) else {
                continue;
            };
            let reach = self.src_fk[h].position - self.src_fk[u].position;
            goals.hands[k] = Some(LimbGoal {
                joints: [uj, lj, hj],
                target: cpos(&self.fk, uj) + self.facing * (reach * self.arm_ratio[k]),
                current: cpos(&self.fk, hj),
                upper: cpos(&self.fk, uj),
                pole: cpos(&self.fk, lj),
                contact: false,
                anchor: None,
            });
        }
        self.goals = goals;
    }

    /// Remembers where the output pose put the feet (the next plant starts there).
    pub(super) fn note_output(&mut self, out: &CharacterPose, solved: bool) {
        if solved {
            self.character.forward(
                &out.local,
                Some((out.translated_joint, out.translation)),
                &mut self.fk,
            );
        }
        for k in 0..2 {
            if let Some(p) = self.foot_points[k] {
                self.feet[k].last = [
                    Some(p.heel.at(&self.fk[p.heel.joint])),
                    Some(p.ball.at(&self.fk[p.ball.joint])),
                ];
            }
            if let Some(g) = self.goals.feet[k] {
                self.feet[k].last_ankle = Some(self.fk[g.joints[2]].w_axis.truncate());
            }
        }
    }
}
