/* The rig firmware on a NUCLEO-F446RE: the board, then the rig's loop once per period and,
 * between periods, every frame handled as it arrives (a command drives the PWM at once). */
#include "board.h"
#include "rig_config.h"
#include "rig_main.h"

static rig_app_t app;

int main(void)
{
    static const rig_config_t cfg = RIG_CONFIG_INIT;
    board_init();
    rig_app_init(&app, &cfg, RIG_CFG_LINKS);
    for (;;) {
        if (board_wait_event()) {
            rig_main_iteration(&app);
        } else {
            rig_main_receive(&app);
        }
    }
}
