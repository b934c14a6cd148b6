//! The soak and chaos run's parts (tests/soak.rs): the fault schedule, the bus observer, the
//! alarm watcher, the socket churn, the MQTT broker and Sparkplug host, the PostgreSQL server,
//! the resource probe and the truth-log judge.
#![allow(dead_code)]

pub mod alarms;
pub mod churn;
pub mod mqtt;
pub mod observer;
pub mod postgres;
pub mod probe;
pub mod schedule;
pub mod truth;
