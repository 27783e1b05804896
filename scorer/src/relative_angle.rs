//! nuPlan's ahead / behind tests (`idm/utils.py`, spec §1.2.1): the angle between the ego heading and the
//! direction from the ego rear axle to the object's polygon centroid. A zero-length direction gives NaN and so
//! neither ahead nor behind.

use sim::geometry::Point;

fn relative_angle_deg(ego: &Point, ego_heading: f64, object: &Point) -> f64 {
    let ax = object.x - ego.x;
    let ay = object.y - ego.y;
    let norm = (ax * ax + ay * ay).sqrt();
    let dot = ego_heading.cos() * (ax / norm) + ego_heading.sin() * (ay / norm);
    dot.acos().abs().to_degrees()
}

/// Within 30° of the ego heading.
pub fn is_agent_ahead(ego: &Point, ego_heading: f64, object: &Point) -> bool {
    relative_angle_deg(ego, ego_heading, object) < 30.0
}

/// More than 150° from the ego heading.
pub fn is_agent_behind(ego: &Point, ego_heading: f64, object: &Point) -> bool {
    relative_angle_deg(ego, ego_heading, object) > 150.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cones() {
        let o = Point::new(0.0, 0.0);
        assert!(is_agent_ahead(&o, 0.0, &Point::new(10.0, 1.0)));
        assert!(!is_agent_ahead(&o, 0.0, &Point::new(1.0, 10.0)));
        assert!(is_agent_behind(&o, 0.0, &Point::new(-10.0, 1.0)));
        assert!(!is_agent_ahead(&o, 0.0, &o) && !is_agent_behind(&o, 0.0, &o));
    }
}
