//! The paper's own numbers (section 4.3), printed beside ours in the report.

use crate::run_config::Algorithm;

/// Table 1: R_max, R_min, R_ave, R_var of the training reward, scenes 1 and 2.
pub fn table1(a: Algorithm, scene: usize) -> Option<[f64; 4]> {
    let rows: [[f64; 4]; 2] = match a {
        Algorithm::Ppo => [[1.0264, 0.6773, 0.9257, 0.0035], [1.0100, -0.4310, 0.8753, 0.0285]],
        Algorithm::Sac => [[0.9955, 0.4053, 0.9518, 0.0121], [0.9950, 0.0591, 0.9454, 0.0220]],
        Algorithm::Gail => [[0.9968, 0.5482, 0.9651, 0.0057], [0.9990, 0.2442, 0.9580, 0.0147]],
        Algorithm::Mag => [[1.0031, 0.8119, 0.9861, 0.0012], [1.0032, 0.1952, 0.9548, 0.0165]],
    };
    rows.get(scene).copied()
}

/// Table 2: training time (s) in scenes 1-3.
pub fn table2_time(a: Algorithm, scene: usize) -> Option<f64> {
    let row = match a {
        Algorithm::Ppo => [1359.3, 1716.1, 1554.4],
        Algorithm::Sac => [2857.7, 3234.2, 2843.8],
        Algorithm::Gail => [1600.4, 1583.1, 1623.7],
        Algorithm::Mag => [2558.1, 2667.3, 2644.2],
    };
    row.get(scene).copied()
}

/// Table 2: collision violations in scene 3.
pub fn table2_cv(a: Algorithm) -> u32 {
    match a {
        Algorithm::Ppo => 4,
        Algorithm::Sac => 4,
        Algorithm::Gail => 2,
        Algorithm::Mag => 1,
    }
}

/// Tables 3 (100,000 steps) and 4 (20,000 steps): d, Var_d, x_a, y_a, x_g, y_g in scenes 1
/// and 2, for PPO, GAIL and MAG.
pub fn tracking(a: Algorithm, scene: usize, long: bool) -> Option<[f64; 6]> {
    let rows: [[f64; 6]; 2] = match (a, long) {
        (Algorithm::Ppo, true) => [
            [1.9280, 0.3661, -7.1558, 5.9853, -8.3558, 6.0639],
            [5.7500, 13.7991, -2.0401, -0.1301, 1.1671, 4.1045],
        ],
        (Algorithm::Gail, true) => [
            [1.5436, 0.3447, 2.6253, 3.6069, 2.9713, 3.5525],
            [1.5337, 0.6411, 0.3701, 10.1977, 0.5142, 9.8918],
        ],
        (Algorithm::Mag, true) => [
            [0.9630, 0.4073, 8.5715, 8.5584, 9.9069, 9.4420],
            [1.1443, 0.5592, -9.0751, -1.3942, -9.1093, -2.4282],
        ],
        (Algorithm::Ppo, false) => [
            [12.8324, 6.2000, 4.0641, 2.9278, -1.0678, 2.4404],
            [11.1855, 3.7951, -7.7581, -0.2228, -1.0512, 2.4347],
        ],
        (Algorithm::Gail, false) => [
            [8.1974, 1.0495, 1.3391, -0.3948, -0.8711, 2.3525],
            [7.1754, 0.7804, -2.3172, 0.7792, -1.2140, 1.5609],
        ],
        (Algorithm::Mag, false) => [
            [1.4853, 0.7206, 5.6856, 7.8973, 6.2315, 7.8203],
            [1.1321, 0.5229, -6.1136, 7.9131, -6.6929, 8.2772],
        ],
        (Algorithm::Sac, _) => return None,
    };
    rows.get(scene).copied()
}
