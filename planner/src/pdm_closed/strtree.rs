//! The item order of a GEOS `TemplateSTRtree` (shapely 2 `STRtree`, node capacity 10): the order in which a query
//! visits the items, and so the order of shapely's `query` results. PDM-Closed's leading-agent search breaks
//! distance ties (objects overlapping the ego footprint, distance 0) by this order.
//!
//! Build (GEOS 3.11): repeatedly, sort the level's nodes by envelope `minx + maxx`, cut them into
//! `ceil(sqrt(ceil(n / capacity)))` vertical slices of `ceil(n / slices)` nodes, sort each slice by `miny + maxy`
//! and group consecutive runs of `capacity` nodes into parents. A query walks children in order, depth first.

use sim::geometry::Aabb;

/// Node capacity of PDM's occupancy maps.
pub const NODE_CAPACITY: usize = 10;

#[derive(Clone, Debug)]
struct Node {
    env: Aabb,
    /// Item index for leaves; children otherwise.
    item: Option<usize>,
    children: Vec<Node>,
}

fn sx(e: &Aabb) -> f64 {
    e.min.x + e.max.x
}

fn sy(e: &Aabb) -> f64 {
    e.min.y + e.max.y
}

fn union(nodes: &[Node]) -> Aabb {
    Aabb::from_points(nodes.iter().flat_map(|n| [n.env.min, n.env.max]).collect::<Vec<_>>().iter())
}

/// Query (visit) order of the items with envelopes `envs`.
pub fn traversal_order(envs: &[Aabb], capacity: usize) -> Vec<usize> {
    let mut level: Vec<Node> =
        envs.iter().enumerate().map(|(i, e)| Node { env: *e, item: Some(i), children: Vec::new() }).collect();
    if level.is_empty() {
        return Vec::new();
    }
    while level.len() > 1 {
        let n = level.len();
        let min_leaf_count = (n as f64 / capacity as f64).ceil();
        let slices = (min_leaf_count.sqrt()).ceil() as usize;
        let per_slice = (n as f64 / slices as f64).ceil() as usize;
        level.sort_by(|a, b| sx(&a.env).total_cmp(&sx(&b.env)));
        let mut parents = Vec::new();
        let mut rest: Vec<Node> = level;
        while !rest.is_empty() {
            let take = per_slice.min(rest.len());
            let mut slice: Vec<Node> = rest.drain(..take).collect();
            slice.sort_by(|a, b| sy(&a.env).total_cmp(&sy(&b.env)));
            while !slice.is_empty() {
                let k = capacity.min(slice.len());
                let children: Vec<Node> = slice.drain(..k).collect();
                parents.push(Node { env: union(&children), item: None, children });
            }
        }
        level = parents;
    }
    let mut out = Vec::with_capacity(envs.len());
    fn walk(n: &Node, out: &mut Vec<usize>) {
        match n.item {
            Some(i) => out.push(i),
            None => n.children.iter().for_each(|c| walk(c, out)),
        }
    }
    walk(&level[0], &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim::geometry::Point;

    #[test]
    fn small_trees_visit_bottom_to_top() {
        let b = |x: f64, y: f64| Aabb { min: Point::new(x, y), max: Point::new(x + 1.0, y + 1.0) };
        assert_eq!(traversal_order(&[b(0.0, 5.0), b(9.0, 1.0), b(3.0, 3.0)], 10), vec![1, 2, 0]);
        assert_eq!(traversal_order(&[b(0.0, 0.0)], 10), vec![0]);
    }
}
