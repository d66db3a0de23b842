# The G1 wireless remote, decoded from LowState.wireless_remote
# (bytes 2-3: u16 button bits; f32 sticks lx @4, rx @8, ry @12, ly @20, little endian).
uint16 BUTTON_R1=1
uint16 BUTTON_L1=2
uint16 BUTTON_START=4
uint16 BUTTON_SELECT=8
uint16 BUTTON_R2=16
uint16 BUTTON_L2=32
uint16 BUTTON_F1=64
uint16 BUTTON_F2=128
uint16 BUTTON_A=256
uint16 BUTTON_B=512
uint16 BUTTON_X=1024
uint16 BUTTON_Y=2048
uint16 BUTTON_UP=4096
uint16 BUTTON_RIGHT=8192
uint16 BUTTON_DOWN=16384
uint16 BUTTON_LEFT=32768

uint16 buttons   # bit set of BUTTON_*
float32 lx       # left stick x, [-1, 1]
float32 ly       # left stick y, [-1, 1]
float32 rx       # right stick x, [-1, 1]
float32 ry       # right stick y, [-1, 1]
