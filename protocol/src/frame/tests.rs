use super::*;

#[test]
fn placeholder_lengths() {
    assert_eq!(MessageType::Setpoint.frame_len(), 16);
    assert_eq!(MAX_FRAME_LEN, 39);
}
