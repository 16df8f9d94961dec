//! The formation's communication graph: a weighted undirected graph G = (v, ζ, C)
//! (paper §II.C). C is symmetric and non-negative with a zero diagonal; vehicle i hears
//! exactly the j with c_ij > 0.

use thiserror::Error;

/// Why a weight matrix is not a valid undirected graph. Indices are 1-based slots.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GraphError {
    #[error("has {rows} rows but the formation has {vehicles} vehicles")]
    RowCount { rows: usize, vehicles: usize },
    #[error("row {row} has {len} entries, expected {vehicles}")]
    RowLength { row: usize, len: usize, vehicles: usize },
    #[error("[{i}][{j}] = {value} is not a finite number")]
    NotFinite { i: usize, j: usize, value: f64 },
    #[error("[{i}][{j}] = {value} is negative; weights must be ≥ 0")]
    Negative { i: usize, j: usize, value: f64 },
    #[error("[{i}][{j}] = {a} but [{j}][{i}] = {b}; the graph must be undirected (c_ij = c_ji)")]
    Asymmetric { i: usize, j: usize, a: f64, b: f64 },
    #[error("[{i}][{i}] = {value}; a vehicle is not its own neighbour (c_ii must be 0)")]
    SelfLoop { i: usize, value: f64 },
    #[error("edge ({i}, {j}) names a vehicle outside 1..={vehicles}")]
    EdgeOutOfRange { i: usize, j: usize, vehicles: usize },
    #[error("edge ({i}, {j}) is listed twice")]
    DuplicateEdge { i: usize, j: usize },
}

/// A validated undirected graph with per-vehicle neighbour lists.
#[derive(Debug, Clone, PartialEq)]
pub struct Graph {
    n: usize,
    weights: Vec<f64>,
    neighbours: Vec<Vec<(usize, f64)>>,
    /// The undirected edges (i < j), listed once: the metrics walk them at every tick.
    edges: Vec<(usize, usize, f64)>,
}

impl Graph {
    /// From a full n×n matrix (0-based storage, 1-based error messages).
    pub fn from_matrix(rows: &[Vec<f64>], vehicles: usize) -> Result<Self, GraphError> {
        if rows.len() != vehicles {
            return Err(GraphError::RowCount {
                rows: rows.len(),
                vehicles,
            });
        }
        for (r, row) in rows.iter().enumerate() {
            if row.len() != vehicles {
                return Err(GraphError::RowLength {
                    row: r + 1,
                    len: row.len(),
                    vehicles,
                });
            }
        }
        let n = vehicles;
        for (i, row) in rows.iter().enumerate() {
            for (j, &value) in row.iter().enumerate() {
                let (i1, j1) = (i + 1, j + 1);
                if !value.is_finite() {
                    return Err(GraphError::NotFinite { i: i1, j: j1, value });
                }
                if value < 0.0 {
                    return Err(GraphError::Negative { i: i1, j: j1, value });
                }
                if i == j && value != 0.0 {
                    return Err(GraphError::SelfLoop { i: i1, value });
                }
                if rows[j][i] != value {
                    return Err(GraphError::Asymmetric {
                        i: i1,
                        j: j1,
                        a: value,
                        b: rows[j][i],
                    });
                }
            }
        }
        Ok(Self::build(n, rows.iter().flatten().copied().collect()))
    }

    /// From an edge list of (i, j, c_ij) with 1-based slots; each edge is undirected.
    pub fn from_edges(vehicles: usize, edges: &[(usize, usize, f64)]) -> Result<Self, GraphError> {
        let n = vehicles;
        let mut weights = vec![0.0; n * n];
        for &(i, j, w) in edges {
            if i == 0 || j == 0 || i > n || j > n {
                return Err(GraphError::EdgeOutOfRange { i, j, vehicles });
            }
            if !w.is_finite() {
                return Err(GraphError::NotFinite { i, j, value: w });
            }
            if w < 0.0 {
                return Err(GraphError::Negative { i, j, value: w });
            }
            if i == j {
                return Err(GraphError::SelfLoop { i, value: w });
            }
            let (a, b) = (i - 1, j - 1);
            if weights[a * n + b] != 0.0 {
                return Err(GraphError::DuplicateEdge { i, j });
            }
            weights[a * n + b] = w;
            weights[b * n + a] = w;
        }
        Ok(Self::build(n, weights))
    }

    /// A ring: i is linked to i ± 1 (mod n) with weight `w`.
    pub fn ring(n: usize, w: f64) -> Self {
        let mut weights = vec![0.0; n * n];
        for i in 0..n {
            for j in [(i + 1) % n, (i + n - 1) % n] {
                if j != i {
                    weights[i * n + j] = w;
                }
            }
        }
        Self::build(n, weights)
    }

    /// Every pair linked with weight `w`.
    pub fn complete(n: usize, w: f64) -> Self {
        let weights = (0..n * n).map(|k| if k / n == k % n { 0.0 } else { w }).collect();
        Self::build(n, weights)
    }

    /// No edges: c_ij = 0 (Remark 3: each vehicle tracks its own path alone).
    pub fn empty(n: usize) -> Self {
        Self::build(n, vec![0.0; n * n])
    }

    fn build(n: usize, weights: Vec<f64>) -> Self {
        let neighbours = (0..n)
            .map(|i| {
                (0..n)
                    .filter_map(|j| Some((j, weights[i * n + j])).filter(|&(_, w)| w > 0.0))
                    .collect()
            })
            .collect::<Vec<Vec<(usize, f64)>>>();
        let edges = neighbours
            .iter()
            .enumerate()
            .flat_map(|(i, list)| {
                list.iter()
                    .filter(move |(j, _)| *j > i)
                    .map(move |&(j, w)| (i, j, w))
            })
            .collect();
        Self {
            n,
            weights,
            neighbours,
            edges,
        }
    }

    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// c_ij, 0-based.
    pub fn weight(&self, i: usize, j: usize) -> f64 {
        self.weights[i * self.n + j]
    }

    /// N_i: (j, c_ij) for every neighbour of i (0-based).
    pub fn neighbours(&self, i: usize) -> &[(usize, f64)] {
        &self.neighbours[i]
    }

    /// The undirected edges (i < j), 0-based.
    pub fn edges(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        self.edges.iter().copied()
    }

    pub fn edge_count(&self) -> usize {
        self.edges.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Vec<Vec<f64>> {
        vec![
            vec![0.0, 1.2, 0.0, 1.0],
            vec![1.2, 0.0, 0.0, 0.0],
            vec![0.0, 0.0, 0.0, 0.8],
            vec![1.0, 0.0, 0.8, 0.0],
        ]
    }

    #[test]
    fn paper_graph_neighbour_lists() {
        let g = Graph::from_matrix(&paper(), 4).unwrap();
        assert_eq!(g.neighbours(0), &[(1, 1.2), (3, 1.0)]);
        assert_eq!(g.neighbours(1), &[(0, 1.2)]);
        assert_eq!(g.neighbours(2), &[(3, 0.8)]);
        assert_eq!(g.neighbours(3), &[(0, 1.0), (2, 0.8)]);
        assert_eq!(g.edge_count(), 3);
        let from_edges = Graph::from_edges(4, &[(1, 2, 1.2), (1, 4, 1.0), (3, 4, 0.8)]).unwrap();
        assert_eq!(g, from_edges);
    }

    #[test]
    fn invalid_matrices_name_the_entry() {
        let mut m = paper();
        m[0][1] = 1.1;
        assert_eq!(
            Graph::from_matrix(&m, 4).unwrap_err(),
            GraphError::Asymmetric {
                i: 1,
                j: 2,
                a: 1.1,
                b: 1.2
            }
        );
        let mut m = paper();
        m[2][3] = -0.8;
        m[3][2] = -0.8;
        assert!(matches!(
            Graph::from_matrix(&m, 4),
            Err(GraphError::Negative { i: 3, j: 4, .. })
        ));
        let mut m = paper();
        m[1][1] = 1.0;
        assert!(matches!(
            Graph::from_matrix(&m, 4),
            Err(GraphError::SelfLoop { i: 2, .. })
        ));
        assert!(matches!(
            Graph::from_matrix(&paper(), 5),
            Err(GraphError::RowCount { .. })
        ));
        let mut m = paper();
        m[0][1] = f64::NAN;
        assert!(matches!(
            Graph::from_matrix(&m, 4),
            Err(GraphError::NotFinite { i: 1, j: 2, .. })
        ));
        assert!(matches!(
            Graph::from_edges(4, &[(1, 5, 1.0)]),
            Err(GraphError::EdgeOutOfRange { .. })
        ));
    }

    #[test]
    fn ring_and_complete_have_the_right_degree() {
        let r = Graph::ring(1000, 1.0);
        assert!((0..1000).all(|i| r.neighbours(i).len() == 2));
        assert_eq!(r.edge_count(), 1000);
        let c = Graph::complete(6, 0.5);
        assert!((0..6).all(|i| c.neighbours(i).len() == 5));
        assert_eq!(c.edge_count(), 15);
    }
}
