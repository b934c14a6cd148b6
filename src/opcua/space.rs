//! The line's address space: its node ids, the nodes themselves, and their values from the
//! control socket's snapshot. Layout and types: docs/integration.md ("OPC UA").
//!
//! ```text
//! Objects/Line/<line id>                      (events: the line's alarms)
//!   Zones/Zone_NN/SetpointSent, SetpointApplied  Double, %
//!                 Mode                           String "auto" | "manual"   (operators write)
//!                 ManualSetpoint                 Double, %                  (operators write)
//!                 State                          String, the writer's zone state
//!   Profile/LaneProfile, LaneValid, ZoneProfile  Double[] / Boolean[] / Double[]
//!           Traverse, Valid                      UInt64, Boolean
//!   Statistics/TwoSigmaRaw, TwoSigmaFiltered, Mean, Range, TwoSigmaCd   Double
//!   Controller/Kind, Held, Steps, Predicted2Sigma                       String, Boolean, …
//! ```

use std::collections::HashMap;

use ua::nodes::{AccessLevel, EventNotifier, ObjectBuilder, VariableBuilder};
use ua::server::address_space::AddressSpace;
use ua::types::{
    DataTypeId, DataValue, DateTime, NodeId, ObjectId, ObjectTypeId, QualifiedName, StatusCode,
    VariableTypeId, Variant,
};

use crate::control_socket::Snapshot;
use crate::shm::{MAX_LANES, MAX_ZONES};
use filmcd_core::control::ControllerKind;
use filmcd_core::zone::{ZoneMode, ZoneState};

/// The namespace of every line's nodes; node ids carry the line id.
pub const NAMESPACE_URI: &str = "urn:filmcd";

/// What a write to a writable node asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Writable {
    Mode,
    ManualSetpoint,
}

/// One zone's nodes.
#[derive(Debug, Clone)]
pub struct ZoneIds {
    pub object: NodeId,
    pub sent: NodeId,
    pub applied: NodeId,
    pub mode: NodeId,
    pub manual: NodeId,
    pub state: NodeId,
}

/// Every node id of one line.
#[derive(Debug)]
pub struct LineSpace {
    pub line_id: String,
    pub ns: u16,
    pub lanes: usize,
    pub line: NodeId,
    pub zones: Vec<ZoneIds>,
    pub lane_profile: NodeId,
    pub lane_valid: NodeId,
    pub zone_profile: NodeId,
    pub traverse: NodeId,
    pub valid: NodeId,
    pub two_sigma_raw: NodeId,
    pub two_sigma_filtered: NodeId,
    pub two_sigma_cd: NodeId,
    pub mean: NodeId,
    pub range: NodeId,
    pub controller_kind: NodeId,
    pub controller_held: NodeId,
    pub controller_steps: NodeId,
    pub predicted_2sigma: NodeId,
    writable: HashMap<NodeId, (usize, Writable)>,
}

/// `Zone_07` for zone 7 (1-based), with as many digits as the line's largest zone and at least 2.
pub fn zone_name(zone: usize, zones: usize) -> String {
    let width = zones.to_string().len().max(2);
    format!("Zone_{zone:0width$}")
}

impl LineSpace {
    pub fn new(ns: u16, line_id: &str, zones: usize, lanes: usize) -> Self {
        let base = format!("Line/{line_id}");
        let id = |path: &str| NodeId::new(ns, format!("{base}/{path}"));
        let zone_ids: Vec<ZoneIds> = (1..=zones.min(MAX_ZONES))
            .map(|z| {
                let zp = format!("Zones/{}", zone_name(z, zones));
                ZoneIds {
                    object: id(&zp),
                    sent: id(&format!("{zp}/SetpointSent")),
                    applied: id(&format!("{zp}/SetpointApplied")),
                    mode: id(&format!("{zp}/Mode")),
                    manual: id(&format!("{zp}/ManualSetpoint")),
                    state: id(&format!("{zp}/State")),
                }
            })
            .collect();
        let writable = zone_ids
            .iter()
            .enumerate()
            .flat_map(|(z, ids)| {
                [
                    (ids.mode.clone(), (z, Writable::Mode)),
                    (ids.manual.clone(), (z, Writable::ManualSetpoint)),
                ]
            })
            .collect();
        Self {
            line_id: line_id.to_string(),
            ns,
            lanes: lanes.min(MAX_LANES),
            line: NodeId::new(ns, base.clone()),
            zones: zone_ids,
            lane_profile: id("Profile/LaneProfile"),
            lane_valid: id("Profile/LaneValid"),
            zone_profile: id("Profile/ZoneProfile"),
            traverse: id("Profile/Traverse"),
            valid: id("Profile/Valid"),
            two_sigma_raw: id("Statistics/TwoSigmaRaw"),
            two_sigma_filtered: id("Statistics/TwoSigmaFiltered"),
            two_sigma_cd: id("Statistics/TwoSigmaCd"),
            mean: id("Statistics/Mean"),
            range: id("Statistics/Range"),
            controller_kind: id("Controller/Kind"),
            controller_held: id("Controller/Held"),
            controller_steps: id("Controller/Steps"),
            predicted_2sigma: id("Controller/Predicted2Sigma"),
            writable,
        }
    }

    /// The zone (0-based) and what a write to `id` asks for; `None` for a read-only node.
    pub fn writable(&self, id: &NodeId) -> Option<(usize, Writable)> {
        self.writable.get(id).copied()
    }

    fn folder_id(&self, name: &str) -> NodeId {
        NodeId::new(self.ns, format!("Line/{}/{name}", self.line_id))
    }

    /// Adds the line's nodes under Objects.
    pub fn insert(&self, space: &mut AddressSpace) {
        let root = NodeId::new(self.ns, "Line");
        ObjectBuilder::new(&root, qn(&root, "Line"), "Line")
            .is_folder()
            .organized_by(ObjectId::ObjectsFolder)
            .insert(space);
        ObjectBuilder::new(&self.line, qn(&root, &self.line_id), self.line_id.as_str())
            .has_type_definition(ObjectTypeId::BaseObjectType)
            .event_notifier(EventNotifier::SUBSCRIBE_TO_EVENTS)
            .organized_by(root)
            .insert(space);
        let folders = ["Zones", "Profile", "Statistics", "Controller"].map(|f| {
            let id = self.folder_id(f);
            ObjectBuilder::new(&id, qn(&id, f), f)
                .is_folder()
                .component_of(self.line.clone())
                .insert(space);
            id
        });
        let [zones_f, profile_f, stats_f, ctl_f] = folders;
        for (z, ids) in self.zones.iter().enumerate() {
            let name = zone_name(z + 1, self.zones.len());
            ObjectBuilder::new(&ids.object, qn(&ids.object, &name), name.as_str())
                .has_type_definition(ObjectTypeId::BaseObjectType)
                .component_of(zones_f.clone())
                .insert(space);
            let parent = &ids.object;
            variable(space, &ids.sent, "SetpointSent", DataTypeId::Double, parent);
            variable(
                space,
                &ids.applied,
                "SetpointApplied",
                DataTypeId::Double,
                parent,
            );
            variable(space, &ids.state, "State", DataTypeId::String, parent);
            writable(space, &ids.mode, "Mode", DataTypeId::String, parent);
            writable(
                space,
                &ids.manual,
                "ManualSetpoint",
                DataTypeId::Double,
                parent,
            );
        }
        array(
            space,
            &self.lane_profile,
            "LaneProfile",
            DataTypeId::Double,
            &profile_f,
        );
        array(
            space,
            &self.lane_valid,
            "LaneValid",
            DataTypeId::Boolean,
            &profile_f,
        );
        array(
            space,
            &self.zone_profile,
            "ZoneProfile",
            DataTypeId::Double,
            &profile_f,
        );
        variable(
            space,
            &self.traverse,
            "Traverse",
            DataTypeId::UInt64,
            &profile_f,
        );
        variable(space, &self.valid, "Valid", DataTypeId::Boolean, &profile_f);
        for (id, name) in [
            (&self.two_sigma_raw, "TwoSigmaRaw"),
            (&self.two_sigma_filtered, "TwoSigmaFiltered"),
            (&self.two_sigma_cd, "TwoSigmaCd"),
            (&self.mean, "Mean"),
            (&self.range, "Range"),
        ] {
            variable(space, id, name, DataTypeId::Double, &stats_f);
        }
        variable(
            space,
            &self.controller_kind,
            "Kind",
            DataTypeId::String,
            &ctl_f,
        );
        variable(
            space,
            &self.controller_held,
            "Held",
            DataTypeId::Boolean,
            &ctl_f,
        );
        variable(
            space,
            &self.controller_steps,
            "Steps",
            DataTypeId::UInt64,
            &ctl_f,
        );
        variable(
            space,
            &self.predicted_2sigma,
            "Predicted2Sigma",
            DataTypeId::Double,
            &ctl_f,
        );
    }

    /// Every variable's value in `snap`; a quantity not published yet reads
    /// `BadWaitingForInitialData`.
    pub fn values(&self, snap: &Snapshot) -> Vec<(NodeId, DataValue)> {
        let now = DateTime::now();
        let mut out = Vec::with_capacity(self.zones.len() * 5 + 16);
        let mut put = |id: &NodeId, v: Option<Variant>| {
            let dv = match v {
                Some(v) => DataValue::new_at(v, now),
                None => DataValue {
                    status: Some(StatusCode::BadWaitingForInitialData),
                    server_timestamp: Some(now),
                    ..Default::default()
                },
            };
            out.push((id.clone(), dv));
        };
        let w = snap.writer.as_deref().filter(|w| w.started == 1);
        let nz = w.map_or(0, |w| (w.zones as usize).min(MAX_ZONES));
        for (z, ids) in self.zones.iter().enumerate() {
            let w = w.filter(|_| z < nz);
            put(&ids.sent, w.map(|w| w.sent_pct[z].into()));
            put(&ids.applied, w.map(|w| w.applied_pct[z].into()));
            put(&ids.manual, w.map(|w| w.manual_pct[z].into()));
            put(
                &ids.mode,
                w.map(|w| mode_name(ZoneMode::from_code(w.mode[z])).into()),
            );
            put(
                &ids.state,
                w.map(|w| {
                    ZoneState::from_code(w.state[z])
                        .map_or("none", ZoneState::name)
                        .into()
                }),
            );
        }
        let p = snap.profile.as_deref().filter(|p| p.profiles > 0);
        let lanes = p.map_or(0, |p| (p.lanes as usize).min(MAX_LANES));
        let zones = p.map_or(0, |p| (p.zones as usize).min(MAX_ZONES));
        put(
            &self.lane_profile,
            p.map(|p| Variant::from(p.lane_pct[..lanes].to_vec())),
        );
        put(
            &self.lane_valid,
            p.map(|p| {
                Variant::from(
                    p.lane_valid[..lanes]
                        .iter()
                        .map(|&v| v == 1)
                        .collect::<Vec<_>>(),
                )
            }),
        );
        put(
            &self.zone_profile,
            p.map(|p| Variant::from(p.zone_pct[..zones].to_vec())),
        );
        put(&self.traverse, p.map(|p| p.traverse.into()));
        put(&self.valid, p.map(|p| (p.valid == 1).into()));
        let st = p.map(|p| p.stats);
        put(&self.two_sigma_raw, st.map(|s| s.raw_2sigma_pct.into()));
        put(
            &self.two_sigma_filtered,
            st.map(|s| s.filtered_2sigma_pct.into()),
        );
        put(&self.two_sigma_cd, st.map(|s| s.cd_2sigma_pct.into()));
        put(&self.mean, st.map(|s| s.mean_um.into()));
        put(&self.range, st.map(|s| s.range_pct.into()));
        let sp = snap.setpoints.as_deref().filter(|x| x.initialised == 1);
        put(
            &self.controller_kind,
            sp.and_then(|x| ControllerKind::from_code(x.controller))
                .map(|k| k.name().into()),
        );
        put(&self.controller_held, sp.map(|x| (x.held == 1).into()));
        put(&self.controller_steps, sp.map(|x| x.steps.into()));
        put(
            &self.predicted_2sigma,
            sp.map(|x| x.predicted_2sigma_pct.into()),
        );
        out
    }
}

pub fn mode_name(m: Option<ZoneMode>) -> &'static str {
    match m {
        Some(ZoneMode::Manual) => "manual",
        _ => "auto",
    }
}

/// Browse names in the line's namespace, as clients address them (`2:Zones`).
fn qn(id: &NodeId, name: &str) -> QualifiedName {
    QualifiedName::new(id.namespace, name)
}

fn base(id: &NodeId, name: &str, ty: DataTypeId, parent: &NodeId) -> VariableBuilder {
    VariableBuilder::new(id, qn(id, name), name)
        .data_type(ty)
        .has_type_definition(VariableTypeId::BaseDataVariableType)
        .component_of(parent.clone())
}

fn variable(space: &mut AddressSpace, id: &NodeId, name: &str, ty: DataTypeId, parent: &NodeId) {
    base(id, name, ty, parent).insert(space);
}

/// Operators may write it; [`super::auth`] takes the write access away from everyone else.
fn writable(space: &mut AddressSpace, id: &NodeId, name: &str, ty: DataTypeId, parent: &NodeId) {
    let rw = AccessLevel::CURRENT_READ | AccessLevel::CURRENT_WRITE;
    base(id, name, ty, parent)
        .access_level(rw)
        .user_access_level(rw)
        .insert(space);
}

fn array(space: &mut AddressSpace, id: &NodeId, name: &str, ty: DataTypeId, parent: &NodeId) {
    // One dimension of any length (0): the lane count is the gauge's, per traverse.
    base(id, name, ty, parent)
        .value_rank(1)
        .array_dimensions(&[0])
        .insert(space);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zone_names_sort_as_numbers() {
        assert_eq!(zone_name(7, 49), "Zone_07");
        assert_eq!(zone_name(7, 300), "Zone_007");
        assert_eq!(zone_name(300, 300), "Zone_300");
    }

    #[test]
    fn only_a_zones_mode_and_manual_setpoint_are_writable() {
        let s = LineSpace::new(2, "l7", 49, 200);
        assert_eq!(s.writable(&s.zones[6].mode), Some((6, Writable::Mode)));
        assert_eq!(
            s.writable(&s.zones[48].manual),
            Some((48, Writable::ManualSetpoint))
        );
        assert_eq!(s.writable(&s.zones[6].sent), None);
        assert_eq!(s.writable(&s.lane_profile), None);
        assert_eq!(
            s.zones[6].mode,
            NodeId::new(2, "Line/l7/Zones/Zone_07/Mode".to_string())
        );
    }
}
