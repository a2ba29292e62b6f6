//! Waymo's `occupancy_flow_submission.proto` (package `waymo.open_dataset.occupancy_flow`,
//! proto2), derived with prost. Field numbers as in waymo-open-dataset's
//! `src/waymo_open_dataset/protos/occupancy_flow_submission.proto`.

/// Occupancy and flow for one waypoint (one second), each a zlib-compressed array.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Waypoint {
    /// uint8 `[256, 256, 1]`: observed-vehicle occupancy, `round(p * 255)`.
    #[prost(bytes = "vec", optional, tag = "1")]
    pub observed_vehicles_occupancy: Option<Vec<u8>>,
    /// uint8 `[256, 256, 1]`: occluded-vehicle occupancy.
    #[prost(bytes = "vec", optional, tag = "2")]
    pub occluded_vehicles_occupancy: Option<Vec<u8>>,
    /// int8 `[256, 256, 2]`: backward flow (dx, dy) in cells, `clip(round(f), -128, 127)`.
    #[prost(bytes = "vec", optional, tag = "3")]
    pub all_vehicles_flow: Option<Vec<u8>>,
}

/// The 8 waypoints of one scenario.
#[derive(Clone, PartialEq, prost::Message)]
pub struct ScenarioPrediction {
    /// `scenario_id` (1): the Waymo Open Motion scenario id.
    #[prost(string, optional, tag = "1")]
    pub scenario_id: Option<String>,
    /// `waypoints` (2): waypoints k = 0..7, (k + 1) seconds into the future.
    #[prost(message, repeated, tag = "2")]
    pub waypoints: Vec<Waypoint>,
}

/// One shard of a submission.
#[derive(Clone, PartialEq, prost::Message)]
pub struct ChallengeSubmission {
    /// `account_name` (1): the e-mail address registered at waymo.com/open.
    #[prost(string, optional, tag = "1")]
    pub account_name: Option<String>,
    /// `unique_method_name` (2): the method's name on the leaderboard.
    #[prost(string, optional, tag = "2")]
    pub unique_method_name: Option<String>,
    /// `authors` (3).
    #[prost(string, repeated, tag = "3")]
    pub authors: Vec<String>,
    /// `affiliation` (4): the authors' institution.
    #[prost(string, optional, tag = "4")]
    pub affiliation: Option<String>,
    /// `description` (5): a brief description of the method.
    #[prost(string, optional, tag = "5")]
    pub description: Option<String>,
    /// `method_link` (6): a link to a paper or page describing the method.
    #[prost(string, optional, tag = "6")]
    pub method_link: Option<String>,
    /// `scenario_predictions` (7): one entry per scenario of the shard.
    #[prost(message, repeated, tag = "7")]
    pub scenario_predictions: Vec<ScenarioPrediction>,
    /// `uses_lidar_data` (8): whether the method uses lidar ([`super::SubmissionWriter`] writes false).
    #[prost(bool, optional, tag = "8")]
    pub uses_lidar_data: Option<bool>,
    /// `uses_camera_data` (9): whether the method uses camera images ([`super::SubmissionWriter`]
    /// writes false).
    #[prost(bool, optional, tag = "9")]
    pub uses_camera_data: Option<bool>,
    /// `uses_public_model_pretraining` (10): whether the method starts from a public pretrained
    /// model ([`super::SubmissionWriter`] writes false).
    #[prost(bool, optional, tag = "10")]
    pub uses_public_model_pretraining: Option<bool>,
    /// `public_model_names` (11): those pretrained models ([`super::SubmissionWriter`] writes
    /// none).
    #[prost(string, repeated, tag = "11")]
    pub public_model_names: Vec<String>,
    /// `num_model_parameters` (12): the model size with a multiplier suffix, e.g. `"12.5M"`.
    #[prost(string, optional, tag = "12")]
    pub num_model_parameters: Option<String>,
}
