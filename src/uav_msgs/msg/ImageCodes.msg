# Autoencoder codes of the front and floor camera images of one control step.
#
# Codes are code_height x code_width values per camera, row-major, from the encoder's last ReLU
# layer. Thesis default 2x2 (4 values per camera).

uint8 MESSAGE_VERSION=1

# stamp = stamp of the two images it encodes [sim time]; frame_id base_link
std_msgs/Header header
# code grid height [1] [@range 1, 64]
uint8 code_height
# code grid width [1] [@range 1, 64]
uint8 code_width
# front camera code, code_height*code_width values [1] [@range 0, inf)
float32[] front
# floor camera code, code_height*code_width values [1] [@range 0, inf)
float32[] floor
# reconstruction MSE of the front image, grayscale scaled to [0, 1] [1] [@range 0, 1]
float32 front_loss
# reconstruction MSE of the floor image [1] [@range 0, 1]
float32 floor_loss
